#!/usr/bin/env python3
"""How `kdem study` scales with the replica count (issue 25): a synthetic study folder
of a large study (default studies/paper.toml: 360 replicas, 40 piles) whose replicas are
copies of one real finished replica and whose piles are copies of one real settled pile,
patched to each pile's settings and sealed again; no physics runs. Then it times

  start   kdem study STUDY: from exec to the first unit's start (the first run banner),
          or to its analysis when every replica is done, then SIGINT (the unit stops
          with a checkpoint; nothing finished is touched)
  plan    kdem study STUDY --plan
  analyse kdem study STUDY --analyse (the figures included)

and how many bytes each reads (rchar of /proc/PID/io, sampled every 5 ms: what the
process read through read(2), page cache hits included).

  python3 bench/study_scale.py --kdem build/kdem --replica RUN_DIR --pile SETTLED_H5 \
      --checkpoint CHECKPOINT_H5 --out /tmp/scale
  python3 bench/study_scale.py ... --resumable 0.5      # half the replicas interrupted
  python3 bench/study_scale.py ... --no-stamps          # records as an older kdem wrote
                                                         # them (every run.h5 and settled.h5
                                                         # read whole at start)

The templates are outputs of scenes/hopper-paper.toml runs (the study's base): RUN_DIR a
finished drain's folder (run.h5, summary.json), SETTLED_H5 a settled pile, CHECKPOINT_H5
a drain's checkpoint (the resumable replicas' copies resume it). Standard library and
h5py (Debian's python3-h5py).
"""
import argparse
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import zlib

import h5py

SEAL_BYTES = 512
SEAL_FORMAT = b"kdem sealed HDF5 1\n"


def reseal(path):
    """Writes kdem's seal (src/io/h5.cpp) for the file's current bytes: its length and
    the CRC-32 of everything after the 512-byte user block."""
    with open(path, "r+b") as f:
        data = f.read()
        crc = zlib.crc32(data[SEAL_BYTES:]) & 0xFFFFFFFF
        block = SEAL_FORMAT + b"bytes %d\ncrc32 %08x\n" % (len(data), crc)
        f.seek(0)
        f.write(block.ljust(SEAL_BYTES, b"\0"))


def templates(args):
    for what, path in (("--replica", os.path.join(args.replica, "run.h5")), ("--pile", args.pile),
                       ("--checkpoint", args.checkpoint)):
        if path and not os.path.isfile(path):
            sys.exit("study_scale.py: %s: %s is not a file" % (what, path))
    if args.resumable > 0 and not args.checkpoint:
        sys.exit("study_scale.py: --resumable needs --checkpoint")
    return args.replica, args.pile, args.checkpoint


def plan(kdem, study, out, extra):
    subprocess.run([kdem, "study", study, "--plan", "--set", "output.dir=" + out] + extra, check=True,
                   stdout=subprocess.DEVNULL, env=dict(os.environ, OMP_NUM_THREADS="2"))
    with open(os.path.join(out, "plan.json")) as f:
        return json.load(f)


def make_pile(out, row, settled, stamps):
    d = os.path.join(out, "piles", row["name"])
    os.makedirs(d, exist_ok=True)
    dst = os.path.join(d, "settled.h5")
    shutil.copyfile(settled, dst)
    with h5py.File(dst, "r+") as f:  # the keys a pile depends on: this pile's (plan.json pile_keys)
        for key, value in row["pile_keys"].items():
            f["/pile"].attrs[key] = float(value)
    reseal(dst)
    rec = {"name": row["name"], "status": "done", "overrides": row["overrides"]}
    if stamps:
        st = os.stat(dst)
        rec["settled_h5"] = {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
    with open(os.path.join(d, "pile.json"), "w") as f:
        json.dump(rec, f, indent=2)


def make_replica(out, index, row, template, checkpoint, base_text, stamps, resumable):
    d = os.path.join(out, "replicas", row["name"])
    os.makedirs(d, exist_ok=True)
    if resumable and checkpoint:
        shutil.copyfile(checkpoint, os.path.join(d, "checkpoint.h5"))
        return
    for name in ("run.h5", "summary.json", "initial.data"):
        if os.path.exists(os.path.join(template, name)):
            shutil.copyfile(os.path.join(template, name), os.path.join(d, name))
    rec = {"name": row["name"], "index": index, "status": "done", "settings": row["settings"],
           "overrides": row["overrides"], "base_text": base_text}
    if stamps:
        st = os.stat(os.path.join(d, "run.h5"))
        rec["run_h5"] = {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
    with open(os.path.join(d, "replica.json"), "w") as f:
        json.dump(rec, f, indent=2)


def build(args):
    template, settled, checkpoint = templates(args)
    if os.path.exists(args.out):
        shutil.rmtree(args.out)
    p = plan(args.kdem, args.study, args.out, args.set)
    rows = p["rows"]
    piles = [r for r in rows if r["kind"] == "pile"]
    reps = [r for r in rows if r["kind"] == "replica"]
    for r in piles:
        make_pile(args.out, r, settled, not args.no_stamps)
    every = int(round(1 / args.resumable)) if args.resumable > 0 else 0
    for k, r in enumerate(reps):
        make_replica(args.out, k, r, template, checkpoint, p["base_text"], not args.no_stamps,
                     every > 0 and k % every == 0)
    size = sum(os.path.getsize(f) for f in glob.glob(os.path.join(args.out, "*", "*", "*")))
    print("synthetic study %s: %d replicas (%d resumable), %d piles, %.2f GB of outputs"
          % (args.out, len(reps), sum(1 for k in range(len(reps)) if every and k % every == 0), len(piles),
             size / 1e9))


class Sampler(threading.Thread):
    """The largest rchar of /proc/PID/io seen while the process lives."""

    def __init__(self, pid):
        super().__init__(daemon=True)
        self.pid, self.rchar, self.done = pid, 0, False

    def run(self):
        while not self.done:
            try:
                with open("/proc/%d/io" % self.pid) as f:
                    for line in f:
                        if line.startswith("rchar:"):
                            self.rchar = max(self.rchar, int(line.split()[1]))
            except OSError:
                return
            time.sleep(0.005)


def timed(cmd, stop_at=None):
    """Seconds and bytes read by cmd; with stop_at, until its stderr shows that text,
    then SIGINT."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, OMP_NUM_THREADS="2"))
    s = Sampler(proc.pid)
    s.start()
    seconds = None
    for line in proc.stderr:
        if stop_at and seconds is None and any(m in line for m in stop_at):
            seconds = time.monotonic() - t0
            time.sleep(0.02)
            proc.send_signal(signal.SIGINT)
    proc.wait()
    s.done = True
    s.join()
    return (seconds if seconds is not None else time.monotonic() - t0), s.rchar, proc.returncode


def measure(args):
    sets = sum((["--set", x] for x in ["output.dir=" + args.out] + args.set), [])
    for what, extra, stop in (("plan", ["--plan"], None), ("start", [], ("| backend ", "[study] analysing")),
                              ("analyse", ["--analyse"], None)):
        if what == "analyse" and args.resumable > 0:
            print("analyse  skipped: the resumable replicas have not finished")
            continue
        sec, rchar, rc = timed([args.kdem, "study", args.study] + sets + extra, stop)
        print("%-8s %7.2f s  %8.1f MB read  (exit %d)" % (what, sec, rchar / 1e6, rc))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kdem", default="build/kdem")
    ap.add_argument("--study", default="studies/paper.toml")
    ap.add_argument("--replica", required=True, help="a finished drain's folder (run.h5, summary.json)")
    ap.add_argument("--pile", required=True, help="a settled pile (settled.h5)")
    ap.add_argument("--checkpoint", help="a drain's checkpoint.h5 (for --resumable)")
    ap.add_argument("--out", default="/tmp/kdem-study-scale")
    ap.add_argument("--resumable", type=float, default=0.0, help="fraction of replicas left interrupted")
    ap.add_argument("--no-stamps", action="store_true", help="records without run.h5 stamps")
    ap.add_argument("--set", action="append", default=[], help="extra --set for every kdem call")
    args = ap.parse_args()
    build(args)
    measure(args)


if __name__ == "__main__":
    main()

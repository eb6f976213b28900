#!/usr/bin/python3
"""Kill-and-resume soak of kdem (issue 14): SIGKILL a small hopper (or a small
batched study) at random moments, resume it each time, and check that its final
outputs equal an uninterrupted run's bit for bit.

  /usr/bin/python3 tests/soak/soak.py hopper --kills 200 --seed 1 --kdem build/kdem --work W
  /usr/bin/python3 tests/soak/soak.py study  --kills 50  --seed 1 --kdem build/kdem --work W

hopper: the tiny hopper of tests/tiny_hopper.hpp (94 spheres, 4 tau settle, 10 tau
drain, about 1.4e5 steps) with a dump and HDF5 snapshots every 5000 steps. First
the uninterrupted reference (no checkpoints), then rounds of the same scene with
`output.checkpoint_every` (500 steps): each attempt is killed with SIGKILL, either
after a random delay (spread over start-up, fill, settle, drain and the final
writes) or aimed: at the creation of a checkpoint's temporary file
(checkpoint.h5.tmp, or checkpoint.new.h5.tmp where kdem keeps checkpoint
generations), at the rotation of the generations (checkpoint.prev.h5 appearing:
between the renames), or at the creation of an
output's temporary file (snapshots/step_*.h5.tmp, snapshots.xdmf.tmp, run.h5.tmp,
summary.json.tmp), optionally a few hundred microseconds later. The next attempt is
`kdem run --resume OUT` when a checkpoint (OUT/checkpoint.h5, checkpoint.new.h5 or
checkpoint.prev.h5) exists, otherwise the first command
again (a kill before the first checkpoint starts again). A round ends when a run
exits 0; its outputs are then compared with the reference: run.h5 (every dataset's
bits and every attribute), summary.json (minus the timing keys), the dump file,
snapshots/*.h5 and snapshots.xdmf, initial.data. Rounds go on until --kills kills.

study: the tiny study of tests/tiny_hopper.hpp (6 replicas: 2 piles settled alone
with checkpoints, then a batch of 5 drains and 1 drain alone with checkpoints:
study.batch_size = 5; the base scene writes final.data), killed (SIGKILL to its process group: kdem and
the plotting script it may have started) and rerun with the same command until it
exits 0; every file of the study directory is compared with an uninterrupted
study's (HDF5 as above, JSON minus timing keys, the rest byte for byte;
execution.json, which describes only the last `kdem study` call, and study.lock are
left out).

Every kill is classified by what was happening: the last phase line of the
attempt's log, and which temporary file (written during the attempt) it left
behind. A table goes to stdout and everything to WORK/soak.json. Exit status 1 on a
mismatch, a crash (a signal other than our SIGKILL, an exit status other than 0), an
error in a resumed run's log, or a hang (an attempt over --timeout seconds).

Runs one kdem at a time with OMP_NUM_THREADS=1 (unless set). Only the standard
library, numpy and h5py.
"""

import argparse
import ctypes
import json
import os
import random
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np

HERE = Path(__file__).resolve().parent

# ----------------------------------------------------------------------------
# scenes (the text of tests/tiny_hopper.hpp, with the soak's outputs added)

def tiny_hopper_scene():
    """The tiny hopper of tests/tiny_hopper.hpp (its first raw string, as
    scripts/compare-backends.sh reads it), with the soak's outputs on."""
    text = (HERE.parent / "tiny_hopper.hpp").read_text()
    scene = text.split('R"(', 1)[1].split(')"', 1)[0]
    scene = re.sub(r"(?m)^thermo_every = .*$", "thermo_every = 2000", scene)
    if not scene.rstrip().endswith('dir = "out"'):
        raise SystemExit("soak: tests/tiny_hopper.hpp no longer ends with [output] dir = \"out\"")
    return scene + 'dump = "traj.dump"\ndump_every = 5000\nsnapshots_h5 = true\nfinal_data = "final.data"\n'


TINY_HOPPER = tiny_hopper_scene()

# The study's base: the tiny hopper with periodic checkpoints (piles and the
# replicas run alone checkpoint; a batch has none). The reference study uses the
# same base (replica.json records the base text).
STUDY_BASE = TINY_HOPPER.replace(
    'dump = "traj.dump"\ndump_every = 5000\nsnapshots_h5 = true\n', "checkpoint_every = 500\n")

def tiny_study():
    """The tests' tiny study (kTinyStudy, the second raw string of
    tests/tiny_hopper.hpp), run in batches of at most 5 here."""
    text = (HERE.parent / "tiny_hopper.hpp").read_text()
    study = text.split('R"(', 2)[2].split(')"', 1)[0]
    if "\nseeds = 1\n" not in study:
        raise SystemExit("soak: tests/tiny_hopper.hpp's tiny study no longer has seeds = 1")
    return study.replace("\nseeds = 1\n", "\nseeds = 1\nbatch_size = 5\n", 1)


TINY_STUDY = tiny_study()

# summary.json / JSON keys and HDF5 attributes that are timings (or per-process
# counters) and may differ between two runs of the same scene (see
# tests/test_hopper.cpp, HopperResume.KillAndInterruptResumeBitIdentical); and
# the study records' stamps of run.h5 and settled.h5 (size and modification
# time: when the file was written, not what it holds, which is compared itself).
TIMING_KEYS = {"wall_seconds", "particle_steps", "particle_steps_per_second", "list_builds", "memory_bytes",
               "memory_bytes_per_particle", "replica_wall_seconds", "execution", "seconds", "run_h5",
               "settled_h5"}
SKIP_FILES = {"execution.json", "study.lock"}

ERROR_RE = re.compile(r"error|exception|terminate|abort|what\(\)|segmentation|HDF5-DIAG|corrupt|"
                      r"cannot|failed|invalid", re.IGNORECASE)
# Lines of a normal log that match the words above.
BENIGN_RE = re.compile(r"error by batch means|flow_rate_err|rel_err|0 failed|\bfailed\)? 0\b")


# ----------------------------------------------------------------------------
# inotify (ctypes): the moment a temporary file is created

IN_CREATE = 0x00000100
IN_MOVED_TO = 0x00000080
IN_ISDIR = 0x40000000
IN_NONBLOCK = os.O_NONBLOCK
IN_CLOEXEC = os.O_CLOEXEC
_libc = ctypes.CDLL("libc.so.6", use_errno=True)


class Watcher:
    """Watches a directory tree for created files (subdirectories added as they appear)."""

    def __init__(self, root):
        self.fd = _libc.inotify_init1(IN_NONBLOCK | IN_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1")
        self.wds = {}
        self.add_tree(Path(root))

    def add(self, path):
        wd = _libc.inotify_add_watch(self.fd, str(path).encode(), IN_CREATE | IN_MOVED_TO)
        if wd >= 0:
            self.wds[wd] = Path(path)

    def add_tree(self, root):
        if not root.is_dir():
            return
        self.add(root)
        for d, subdirs, _ in os.walk(root):
            for s in subdirs:
                self.add(Path(d) / s)

    def events(self, timeout):
        """Created paths within `timeout` seconds (may be empty)."""
        r, _, _ = select.select([self.fd], [], [], max(timeout, 0.0))
        if not r:
            return []
        try:
            buf = os.read(self.fd, 65536)
        except BlockingIOError:
            return []
        out, i = [], 0
        while i + 16 <= len(buf):
            wd, mask, _cookie, n = struct.unpack_from("iIII", buf, i)
            name = buf[i + 16:i + 16 + n].rstrip(b"\0").decode(errors="replace")
            i += 16 + n
            base = self.wds.get(wd)
            if base is None:
                continue
            p = base / name
            if mask & IN_ISDIR:
                self.add_tree(p)
            else:
                out.append(p)
        return out

    def close(self):
        os.close(self.fd)


# ----------------------------------------------------------------------------
# comparison

def h5_contents(path):
    """{"/obj:attr" or "/dataset": bytes} of every attribute and dataset."""
    out = {}

    def attrs(name, obj):
        for k, v in obj.attrs.items():
            if k in TIMING_KEYS:
                continue
            a = np.asarray(v)
            out[f"{name}:@{k}"] = (str(a.dtype), a.shape, a.tobytes() if a.dtype.kind != "O" else repr(v))

    with h5py.File(path, "r") as f:
        attrs("/", f)

        def visit(name, obj):
            attrs("/" + name, obj)
            if isinstance(obj, h5py.Dataset):
                a = obj[()]
                a = np.asarray(a)
                out["/" + name] = (str(a.dtype), a.shape, a.tobytes() if a.dtype.kind != "O" else repr(a.tolist()))
            elif isinstance(obj, h5py.Group):
                out["/" + name + "/"] = ("group",)

        f.visititems(visit)
    return out


def snapshot_rows_equal_by_id(a, b):
    """Whether two snapshots hold the same rows, each set sorted by /id."""
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        ia, ib = fa["id"][()], fb["id"][()]
        if ia.shape != ib.shape:
            return False
        oa, ob = np.argsort(ia, kind="stable"), np.argsort(ib, kind="stable")
        for k in fa.keys():
            if k not in fb or fa[k].shape != fb[k].shape:
                return False
            if fa[k][()][oa].tobytes() != fb[k][()][ob].tobytes():
                return False
        return set(fa.keys()) == set(fb.keys()) and dict(fa.attrs) == dict(fb.attrs)


# --tolerate: known differences reported apart (not failures): "snapshot-order"
# (snapshots/step_*.h5 rows equal once sorted by /id), "dump-box" (dump frames equal
# but for their BOX BOUNDS lines).
TOLERATE = set()
TOLERATED = "tolerated: "


def mask_dump_box(text):
    lines = text.split(b"\n")
    for i, line in enumerate(lines):
        if line.startswith(b"ITEM: BOX BOUNDS"):
            for k in range(i + 1, min(i + 4, len(lines))):
                lines[k] = b"<box>"
    return b"\n".join(lines)


def diff_h5(a, b):
    try:
        ca, cb = h5_contents(a), h5_contents(b)
    except Exception as e:  # noqa: BLE001 (an unreadable file is a mismatch)
        return [f"unreadable: {e}"]
    if ca != cb and Path(a).name.startswith("step_") and snapshot_rows_equal_by_id(a, b):
        # the same rows in another order (the particles' memory order)
        return [("%s" % TOLERATED if "snapshot-order" in TOLERATE else "") +
                "rows in another order (equal once sorted by /id)"]
    d = []
    for k in sorted(set(ca) | set(cb)):
        if k not in ca:
            d.append(f"{k} only in the soak run")
        elif k not in cb:
            d.append(f"{k} missing in the soak run")
        elif ca[k] != cb[k]:
            d.append(f"{k} differs")
    return d


def strip_timing(j):
    if isinstance(j, dict):
        return {k: strip_timing(v) for k, v in j.items() if k not in TIMING_KEYS}
    if isinstance(j, list):
        return [strip_timing(v) for v in j]
    return j


def diff_json(a, b):
    try:
        ja, jb = json.loads(Path(a).read_text()), json.loads(Path(b).read_text())
    except Exception as e:  # noqa: BLE001
        return [f"unreadable: {e}"]
    ja, jb = strip_timing(ja), strip_timing(jb)
    if ja == jb:
        return []
    if isinstance(ja, dict) and isinstance(jb, dict):
        return [f"key {k}: {ja.get(k)!r} != {jb.get(k)!r}" for k in sorted(set(ja) | set(jb))
                if ja.get(k) != jb.get(k)][:20]
    return ["contents differ"]


def diff_file(a, b):
    a, b = Path(a), Path(b)
    if a.suffix == ".h5":
        return diff_h5(a, b)
    if a.suffix == ".json":
        return diff_json(a, b)
    ba, bb = a.read_bytes(), b.read_bytes()
    if ba != bb:
        if a.suffix == ".dump" and mask_dump_box(ba) == mask_dump_box(bb):
            return [(TOLERATED if "dump-box" in TOLERATE else "") + "only the frames' BOX BOUNDS lines differ"]
        return [f"bytes differ ({len(ba)} vs {len(bb)} bytes)"]
    return []


def listing(root):
    """Relative paths of the result files under root (temporaries, checkpoints and skipped files apart)."""
    files, junk = set(), []
    for p in Path(root).rglob("*"):
        if not p.is_file():
            continue
        rel = p.relative_to(root).as_posix()
        if ".tmp" in p.name or CHECKPOINT_RE.match(p.name):
            junk.append(rel)
        elif p.name not in SKIP_FILES:
            files.add(rel)
    return files, sorted(junk)


def compare_trees(ref, got):
    """(number of files compared, [mismatch lines], [left-over temporaries/checkpoints])."""
    fr, _ = listing(ref)
    fg, junk = listing(got)
    bad = [f"{f}: missing" for f in sorted(fr - fg)] + [f"{f}: not in the reference" for f in sorted(fg - fr)]
    tolerated = []
    for f in sorted(fr & fg):
        for d in diff_file(Path(ref) / f, Path(got) / f):
            (tolerated if d.startswith(TOLERATED) else bad).append(f"{f}: {d}")
    return len(fr), bad, junk, tolerated


# ----------------------------------------------------------------------------
# running and killing

# A checkpoint generation (checkpoint.h5; with generations also checkpoint.new.h5,
# checkpoint.prev.h5; set aside as *.damaged).
CHECKPOINT_RE = re.compile(r"^checkpoint(\.new|\.prev)?\.h5(\.damaged)?$")


def has_checkpoint(out):
    return any((Path(out) / n).exists() for n in ("checkpoint.h5", "checkpoint.new.h5", "checkpoint.prev.h5"))


def tmp_state(out):
    """{path: (mtime_ns, size)} of the temporary files and checkpoint generations under out."""
    s = {}
    if Path(out).exists():
        for p in list(Path(out).rglob("*.tmp*")) + list(Path(out).rglob("checkpoint*.h5")):
            try:
                st = p.stat()
                s[p.relative_to(out).as_posix()] = (st.st_mtime_ns, st.st_size)
            except FileNotFoundError:
                pass
    return s


def tmp_kind(rel):
    name = rel.rsplit("/", 1)[-1]
    if "(rotation" in name:
        return "checkpoint rotation (between the renames)"
    if name.startswith("checkpoint"):
        return "checkpoint write"
    if name.startswith("settled.h5"):
        return "pile write (settled.h5)"
    if name.startswith("step_"):
        return "output write (snapshot)"
    if name.startswith("snapshots.xdmf"):
        return "output write (snapshots.xdmf)"
    if name.startswith(("run.h5", "summary.json", "final.data")):
        return "output write (run.h5/summary.json/final.data)"
    if name.startswith("initial.data"):
        return "output write (initial.data)"
    if name.startswith(("study.h5", "exponents", "fits.md", "study.json", "execution.json")) or name.endswith(".png"):
        return "study analysis write"
    if name.startswith(("replica.json", "pile.json")):
        return "record write (replica/pile.json)"
    return "output write (other)"


CHILD = {"pgid": None}  # the running kdem's process group, killed if the soak itself is stopped


def _stop(signum, _frame):
    if CHILD["pgid"]:
        try:
            os.killpg(CHILD["pgid"], signal.SIGKILL)
        except ProcessLookupError:
            pass
    sys.exit(128 + signum)


class Killer:
    def __init__(self, rng, timeout, mode):
        self.rng, self.timeout, self.mode = rng, timeout, mode

    def plan(self, plans, weights):
        return self.rng.choices(plans, weights)[0]

    def attempt(self, cmd, cwd, out, log, plan):
        """Runs cmd once and kills it as `plan` says. Returns a record."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if self.mode == "hopper":
            (out / "snapshots").mkdir(exist_ok=True)
        before = tmp_state(out)
        watcher = Watcher(out)
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("OMP_WAIT_POLICY", "passive")
        t0 = time.monotonic()
        with open(log, "wb") as lf:
            p = subprocess.Popen(cmd, cwd=cwd, stdout=lf, stderr=subprocess.STDOUT, env=env,
                                 start_new_session=True)
        CHILD["pgid"] = p.pid
        kind, arg = plan
        killed_at, hit = None, None
        deadline = t0 + self.timeout
        if kind == "delay":
            kill_time = t0 + arg
        else:
            kill_time = None
            pattern, nth, lag = arg
            seen = 0
        while p.poll() is None:
            now = time.monotonic()
            if now > deadline:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
                watcher.close()
                return {"plan": kind, "status": "hang", "seconds": now - t0}
            if kill_time is not None and now >= kill_time:
                break
            wait = min(deadline, kill_time or deadline) - now
            for ev in watcher.events(min(wait, 0.05)):
                if kind == "aim" and re.search(pattern, ev.name):
                    seen += 1
                    if seen >= nth:
                        hit = ev.relative_to(out).as_posix()
                        kill_time = time.monotonic() + lag
                        break
        if p.poll() is None:
            # the kill
            while time.monotonic() < kill_time:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
                killed_at = time.monotonic() - t0
            except ProcessLookupError:
                pass
        rc = p.wait()
        CHILD["pgid"] = None
        # the plotting child of a study may outlive kdem by a moment: wait for the group
        for _ in range(200):
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.01)
        watcher.close()
        after = tmp_state(out)
        changed = sorted(k for k, v in after.items() if before.get(k) != v)
        left = [k for k in changed if ".tmp" in k]
        # generations: a folder left without checkpoint.h5 but with checkpoint.new.h5 or
        # checkpoint.prev.h5 written during the attempt: killed between the renames
        for k in changed:
            d, name = k.rsplit("/", 1) if "/" in k else ("", k)
            if name in ("checkpoint.new.h5", "checkpoint.prev.h5") and \
                    not (out / d / "checkpoint.h5").exists() and k not in left:
                left.append(k + " (rotation: no checkpoint.h5)")
        return {"plan": kind if kind == "delay" else f"aim:{pattern}", "rc": rc, "killed": rc == -signal.SIGKILL and killed_at is not None,
                "seconds": time.monotonic() - t0, "killed_at": killed_at, "aimed_hit": hit, "tmp_left": left}


def last_phase_hopper(text, resume):
    """What the run was doing when its log ended: its last phase line."""
    tag = "resume (start-up, loading the checkpoint)" if resume else "start-up"
    for line in text.splitlines():
        if "resuming at step" in line:
            tag = "resume (start-up, loading the checkpoint)"
        elif line.startswith("[dt]"):
            tag = tag if resume else "fill"  # the fill and overlap deletion follow
        elif line.startswith("[fill]"):
            tag = "settle"  # the fill is done
        elif line.startswith("[settle]"):
            tag = "settle" if re.match(r"\[settle\] step ", line) else "drain"  # the settle's end line
        elif line.startswith("[drain]"):
            tag = "drain"
        elif line.startswith("hopper a ="):
            tag = "finish (after the outputs)"
    return tag


def last_phase_study(text, resume):
    tag = "start-up (rerun)" if resume else "start-up"
    for line in text.splitlines():
        if line.startswith("[study] pile"):
            tag = "pile settle (alone)"
        elif line.startswith("[study] batch of"):
            tag = "batch drain"
        elif line.startswith("[study] replica"):
            tag = "replica alone"
        elif line.startswith("[study] analysing") or line.startswith("[study] ran "):
            tag = "analysis"
        elif line.startswith("[study] wrote"):
            tag = "figures"
        elif line.startswith("[study]") and ("replicas (" in line or "plan:" in line):
            tag = "plan"
    return tag


def log_errors(text):
    bad = []
    for line in text.splitlines():
        if ERROR_RE.search(line) and not BENIGN_RE.search(line):
            bad.append(line.strip()[:300])
    return bad


# ----------------------------------------------------------------------------

def kdem_run(kdem, cwd, args, log, timeout):
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OMP_WAIT_POLICY", "passive")
    t0 = time.monotonic()
    with open(log, "wb") as lf:
        try:
            rc = subprocess.run([kdem] + args, cwd=cwd, stdout=lf, stderr=subprocess.STDOUT, env=env,
                                timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = "hang"
    return rc, time.monotonic() - t0


def mismatch_kinds(rounds):
    """{"file pattern: what": rounds} over the rounds' mismatches (step numbers folded)."""
    kinds = {}
    for rr in rounds:
        seen = set()
        for m in rr.get("mismatches", []):
            m = re.sub(r"step_\d+", "step_*", m)
            m = re.sub(r"r\d{4}_[^/]*", "r*", m)
            m = re.sub(r"\(\d+ vs \d+ bytes\)", "", m)
            m = re.sub(r"(key [^:]+): .*", r"\1 differs", m)
            seen.add(m)
        for m in seen:
            kinds[m] = kinds.get(m, 0) + 1
    return kinds


def soak(args):
    mode = args.mode
    work = Path(args.work).resolve()
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    kdem = str(Path(args.kdem).resolve())
    rng = random.Random(args.seed)
    t_start = time.monotonic()
    failures = []

    def write_inputs(d):
        d.mkdir(parents=True, exist_ok=True)
        if mode == "hopper":
            (d / "scene.toml").write_text(TINY_HOPPER)
        else:
            (d / "base.toml").write_text(STUDY_BASE)
            (d / "study.toml").write_text(TINY_STUDY)

    first_cmd = ["run", "scene.toml"] if mode == "hopper" else ["study", "study.toml"]
    out_name = "out" if mode == "hopper" else "S"

    # the reference: uninterrupted (the hopper without checkpoints)
    ref = work / "ref"
    write_inputs(ref)
    rc, ref_seconds = kdem_run(kdem, ref, first_cmd, ref / "log.txt", args.timeout)
    if rc != 0:
        print(f"soak: the reference run failed (rc {rc}); see {ref / 'log.txt'}", file=sys.stderr)
        return 1
    print(f"[soak] {mode}: reference in {ref_seconds:.1f} s", flush=True)

    # what the kills aim at, and how often
    if mode == "hopper":
        extra = ["--set", f"output.checkpoint_every={args.checkpoint_every}"]
        aims = [(r"^checkpoint(\.new)?\.h5\.tmp$", 6), (r"^checkpoint\.prev\.h5$", 2),
                (r"^step_.*\.h5\.tmp$", 3), (r"^snapshots\.xdmf\.tmp$", 3),
                (r"^(run\.h5|summary\.json|final\.data)\.tmp$", 3)]
    else:
        extra = []
        aims = [(r"^checkpoint(\.new)?\.h5\.tmp$", 6), (r"^checkpoint\.prev\.h5$", 2), (r"^settled\.h5\.tmp$", 1), (r"^(run\.h5|summary\.json)\.tmp$", 4),
                (r"^(replica|pile)\.json\.tmp$", 3), (r"^(study\.h5|study\.json|exponents\.csv|fits\.md)\.tmp$", 1),
                (r"\.tmp\.png$", 1)]
    # the typical length of an attempt (the reference's time, plus checkpoints)
    span = ref_seconds * (1.3 if mode == "hopper" else 1.0)
    killer = Killer(rng, args.timeout, mode)
    kills, rounds, attempts = [], [], 0
    while len(kills) < args.kills:
        r = len(rounds) + 1
        rdir = work / f"round{r:03d}"
        write_inputs(rdir)
        out = rdir / out_name
        n_attempt, t_round = 0, time.monotonic()
        round_rec = {"round": r, "attempts": []}
        while True:
            n_attempt += 1
            attempts += 1
            if mode == "hopper" and has_checkpoint(out):
                cmd = ["run", "--resume", out_name]
            else:
                cmd = list(first_cmd) + extra
            resumed = cmd[1] == "--resume" or (mode == "study" and n_attempt > 1)
            log = rdir / f"attempt{n_attempt:03d}.log"
            if len(kills) >= args.kills:
                plan = ("delay", 1e9)  # enough kills: let it finish
            else:
                u = rng.random()
                fresh = mode == "hopper" and cmd[1] != "--resume"
                if fresh and rng.random() < 0.4:  # the first attempt: start-up, the fill, initial.data
                    if rng.random() < 0.5:
                        plan = ("aim", (r"^initial\.data\.tmp$", 1, rng.choice([0.0, rng.uniform(0, 0.001)])))
                    else:
                        plan = ("delay", rng.uniform(0.0, 0.06))
                elif u < 0.35:  # aimed at a temporary file's creation
                    pat, _ = rng.choices(aims, [w for _, w in aims])[0]
                    nth = rng.randint(1, 40) if "checkpoint" in pat else rng.randint(1, 4)
                    lag = rng.choice([0.0, 0.0, rng.uniform(0, 0.002)])
                    plan = ("aim", (pat, nth, lag))
                elif u < 0.45:  # start-up, fill, the resume's loading
                    plan = ("delay", rng.uniform(0.0, 0.08))
                else:  # anywhere in a run
                    plan = ("delay", rng.uniform(0.0, span * args.delay_fraction))
            rec = killer.attempt([kdem] + cmd, rdir, out, log, plan)
            text = log.read_text(errors="replace")
            rec["cmd"] = " ".join(cmd)
            rec["phase"] = last_phase_hopper(text, resumed) if mode == "hopper" else last_phase_study(text, resumed)
            if rec.get("status") == "hang":
                failures.append(f"round {r} attempt {n_attempt}: hang (over {args.timeout} s): {log}")
                round_rec["attempts"].append(rec)
                break
            errs = log_errors(text)
            if errs:
                rec["log_errors"] = errs
                failures.append(f"round {r} attempt {n_attempt} ({rec['cmd']}): error in the log {log}: {errs[0]}")
            round_rec["attempts"].append(rec)
            if rec["killed"]:
                what = sorted((tmp_kind(t) for t in rec["tmp_left"]), key=lambda w: "rotation" not in w)
                rec["what"] = what[0] if what else rec["phase"]
                kills.append(rec)
                continue
            if rec["rc"] != 0:
                failures.append(f"round {r} attempt {n_attempt} ({rec['cmd']}): exit status {rec['rc']} "
                                f"(phase {rec['phase']}); log {log}")
                break
            break  # finished
        round_rec["seconds"] = time.monotonic() - t_round
        round_rec["kills"] = sum(1 for a in round_rec["attempts"] if a.get("killed"))
        last = round_rec["attempts"][-1]
        if last.get("rc") == 0:
            n, bad, junk, tol = compare_trees(ref / out_name, out)
            round_rec.update(files_compared=n, mismatches=bad, leftovers=junk, tolerated=tol)
            if bad:
                failures.append(f"round {r}: {len(bad)} mismatches against the reference: " + "; ".join(bad[:8]))
            if [j for j in junk if CHECKPOINT_RE.match(j.rsplit("/", 1)[-1])]:
                failures.append(f"round {r}: a finished run left a checkpoint: {junk}")
        rounds.append(round_rec)
        print(f"[soak] round {r}: {round_rec['kills']} kills, {len(round_rec['attempts'])} attempts, "
              f"{round_rec['seconds']:.1f} s, "
              f"{'equal' if last.get('rc') == 0 and not round_rec.get('mismatches') else 'FAILED'} "
              f"({len(kills)} kills so far)", flush=True)
        if failures and not args.keep_going:
            break

    # the table
    by = {}
    for k in kills:
        key = (k["phase"], k["what"] if k["what"] != k["phase"] else "-")
        by[key] = by.get(key, 0) + 1
    by_plan = {}
    for k in kills:
        by_plan[k["plan"]] = by_plan.get(k["plan"], 0) + 1
    total = time.monotonic() - t_start
    all_equal = all(rr.get("files_compared") and not rr.get("mismatches") for rr in rounds)
    leftovers = sorted({j for rr in rounds for j in rr.get("leftovers", [])})
    tolerated_rounds = sum(1 for rr in rounds if rr.get("tolerated"))
    tolerated_files = sum(len(rr.get("tolerated", [])) for rr in rounds)
    print(f"\n{mode} soak: {len(kills)} kills over {len(rounds)} rounds ({attempts} attempts), "
          f"{total:.0f} s wall; reference {ref_seconds:.1f} s")
    print("| phase (last log line) | temporary file left (what was being written) | kills |")
    print("|---|---|---|")
    for (ph, what), n in sorted(by.items(), key=lambda kv: -kv[1]):
        print(f"| {ph} | {what} | {n} |")
    print("| aimed at / timed | | |")
    for pl, n in sorted(by_plan.items()):
        print(f"| {pl} | | {n} |")
    print(f"all outputs equal to the reference: {'yes' if all_equal and not failures else 'NO'}"
          f" ({sum(rr.get('files_compared', 0) for rr in rounds)} file comparisons)")
    if tolerated_files:
        kinds = sorted({t.split(TOLERATED, 1)[1] for rr in rounds for t in rr.get("tolerated", [])})
        print(f"tolerated (--tolerate {args.tolerate}): {tolerated_files} file differences in {tolerated_rounds} "
              f"of {len(rounds)} rounds: " + "; ".join(kinds))
    if leftovers:
        print("temporary files left in finished output directories: " + ", ".join(leftovers[:10]))
    kinds = mismatch_kinds(rounds)
    if kinds:
        print("| mismatch (file: what) | rounds |")
        print("|---|---|")
        for k, n in sorted(kinds.items(), key=lambda kv: -kv[1]):
            print(f"| {k} | {n} |")
    for f in failures:
        print("FAIL: " + f)
    res = {"mode": mode, "seed": args.seed, "kdem": kdem, "kills": len(kills), "rounds": len(rounds),
           "attempts": attempts, "wall_seconds": total, "reference_seconds": ref_seconds,
           "kills_by_phase": {f"{ph} | {w}": n for (ph, w), n in by.items()}, "kills_by_plan": by_plan,
           "all_equal": all_equal and not failures, "failures": failures, "leftover_temporaries": leftovers,
           "mismatch_kinds": mismatch_kinds(rounds), "tolerate": sorted(TOLERATE), "tolerated_rounds": tolerated_rounds, "tolerated_files": tolerated_files,
           "rounds_detail": rounds}
    (work / "soak.json").write_text(json.dumps(res, indent=1, default=str) + "\n")
    return 1 if failures or not all_equal else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=["hopper", "study"])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--kdem", default=os.environ.get("KDEM", "build/kdem"))
    ap.add_argument("--work", default=None, help="work directory (default soak-MODE)")
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds an attempt may take (a hang)")
    ap.add_argument("--checkpoint-every", type=int, default=500)
    ap.add_argument("--delay-fraction", type=float, default=0.35,
                    help="timed kills fall uniformly in [0, this x the reference's time]")
    ap.add_argument("--keep-going", action="store_true", help="go on after a failed round")
    ap.add_argument("--tolerate", default="",
                    help="comma-separated known differences to report apart instead of failing: snapshot-order "
                         "(snapshot rows equal once sorted by /id), dump-box (dump equal but for BOX BOUNDS lines)")
    args = ap.parse_args()
    TOLERATE.update(t for t in args.tolerate.split(",") if t)
    args.work = args.work or f"soak-{args.mode}"
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    sys.exit(soak(args))


if __name__ == "__main__":
    main()

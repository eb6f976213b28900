#!/usr/bin/python3
"""Memory flatness over a long run (issue 14): a small hopper run for 10^6 steps
with its resident set size (VmRSS of /proc/PID/status) sampled every second.

  /usr/bin/python3 tests/soak/rss.py --kdem build/kdem [--work W] [--steps 1000000]

The scene: the quick study's hopper (width 24, height 40, depth 1.2, 3000 centres
drawn, about 700 kept, opening 5, mu_W 0.3), made to run exactly --steps steps:
half of them settling (settle_ke = 1e-12 and settle_window = 0, so only
hopper.settle_max_time = steps/2 x dt ends the settle) and half draining
(hopper.drain_max_time = steps/2 x dt, hopper.clog_time = 1e6 so a clog does not
end it; drain_stop_fraction and flow_rate_rel_err off), writing a checkpoint every
5000 steps and a dump frame and HDF5 snapshot every 10000 (--no-outputs: none). The
run's step comes from its log (run.thermo_every = 10000).

Reported: RSS at the start (first sample past set-up), peak and end; the growth
after the first 10 % of the run and over the last half; the jumps (> --jump KiB
between two samples) and when they happened. The engine's own account of its
memory, summary.json's memory_bytes (every device view at its capacity: the
particles, the neighbour list and the history map, which grow on demand and never
shrink), is taken at the end of the run and, from a second run of the same
trajectory cut at 10 % (settle_max_time = 10 % of the steps, one drain step), at
10 %. The verdict "flat" needs the RSS growth after 10 % to be at most that
capacity growth plus --slack KiB (allocator and page-cache noise), and the last
half to grow less than --slack KiB.

Writes WORK/rss.csv (seconds, step, rss_kib) and WORK/rss.json; exit 1 when not
flat or the run failed.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

SCENE = """# rss.py: a small hopper for 10^6 steps (see tests/soak/rss.py)
[run]
dt = 1e-4
seed = 3
thermo_every = 10000

[hopper]
width = 24.0
height = 40.0
depth = 1.2
opening = 5.0
fill = 3000
mu_wall = 0.3
mu_side = 0.3
settle_ke = 1e-12
settle_window = 0
settle_max_time = {settle}
clog_time = 1e6
drain_max_time = {drain}
field_height = 20.0

[contact]
kn = 2.0e5
gamma_n = 50.0
gamma_t = 0.0
mu = 0.86

[output]
dir = "out"
{outputs}"""

# --outputs (the default): the write paths too, so that a leak per checkpoint or
# per snapshot shows: a checkpoint every 5000 steps (200), a dump frame and an
# HDF5 snapshot every 10000 (100 each).
OUTPUTS = """checkpoint_every = 5000
dump = "traj.dump"
dump_every = 10000
snapshots_h5 = true
"""

STEP_RE = re.compile(rb"\[(settle|drain)\] step (\d+)")


def vmrss_kib(pid):
    try:
        with open(f"/proc/{pid}/status", "rb") as f:
            for line in f:
                if line.startswith(b"VmRSS:"):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def last_step(log):
    try:
        with open(log, "rb") as f:
            f.seek(max(0, os.path.getsize(log) - 4096))
            tail = f.read()
    except FileNotFoundError:
        return None
    m = list(STEP_RE.finditer(tail))
    return int(m[-1].group(2)) if m else None


def run(kdem, d, settle, drain, interval, sample, outputs):
    d.mkdir(parents=True, exist_ok=True)
    (d / "scene.toml").write_text(SCENE.format(settle=settle, drain=drain, outputs=OUTPUTS if outputs else ""))
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OMP_WAIT_POLICY", "passive")
    log = d / "log.txt"
    t0 = time.monotonic()
    rows = []
    with open(log, "wb") as lf:
        p = subprocess.Popen([kdem, "run", "scene.toml"], cwd=d, stdout=lf, stderr=subprocess.STDOUT, env=env)
        while p.poll() is None:
            if sample:
                r = vmrss_kib(p.pid)
                if r is not None:
                    rows.append((time.monotonic() - t0, last_step(log), r))
            time.sleep(interval if sample else 0.2)
    rc = p.wait()
    s = {}
    if (d / "out" / "summary.json").exists():
        s = json.loads((d / "out" / "summary.json").read_text())
    return rc, time.monotonic() - t0, rows, s


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kdem", default=os.environ.get("KDEM", "build/kdem"))
    ap.add_argument("--work", default="rss-work")
    ap.add_argument("--steps", type=int, default=1000000)
    ap.add_argument("--interval", type=float, default=1.0, help="seconds between samples")
    ap.add_argument("--jump", type=float, default=256.0, help="KiB between two samples that counts as a jump")
    ap.add_argument("--slack", type=float, default=1024.0, help="KiB of growth allowed beyond the capacity growth")
    ap.add_argument("--no-outputs", dest="outputs", action="store_false",
                    help="no checkpoints, dump or snapshots (the stepping alone)")
    args = ap.parse_args()
    kdem = str(Path(args.kdem).resolve())
    work = Path(args.work).resolve()
    if work.exists():
        shutil.rmtree(work)
    dt = 1e-4
    half = args.steps // 2
    settle, drain = half * dt, (args.steps - half) * dt

    # the engine's memory at 10 %: the same trajectory cut there
    rc10, w10, _, s10 = run(kdem, work / "cut10", round(0.1 * args.steps * dt, 10), dt, 0.2, False, args.outputs)
    # the long run, sampled
    rc, wall, rows, s = run(kdem, work / "long", settle, drain, args.interval, True, args.outputs)
    with open(work / "rss.csv", "w") as f:
        f.write("seconds,step,rss_kib\n")
        for t, st, r in rows:
            f.write(f"{t:.2f},{'' if st is None else st},{r}\n")
    ok = rc == 0 and rc10 == 0 and len(rows) >= 10
    res = {"kdem": kdem, "steps_requested": args.steps, "outputs": args.outputs, "exit": rc, "wall_seconds": wall, "samples": len(rows)}
    if rows:
        # the first sample past set-up (the first with a step in the log), else the first
        started = [r for r in rows if r[1] is not None]
        start = started[0] if started else rows[0]
        i0 = rows.index(start)
        i10 = next((k for k, r in enumerate(rows) if r[1] is not None and r[1] >= 0.1 * args.steps), len(rows) // 10)
        i50 = next((k for k, r in enumerate(rows) if r[1] is not None and r[1] >= 0.5 * args.steps), len(rows) // 2)
        peak = max(rows[i0:], key=lambda r: r[2])
        end = rows[-1]
        after10 = max(r[2] for r in rows[i10:]) - rows[i10][2]
        last_half = max(r[2] for r in rows[i50:]) - rows[i50][2]
        jumps = [{"seconds": round(rows[k][0], 1), "step": rows[k][1], "kib": rows[k][2] - rows[k - 1][2]}
                 for k in range(i0 + 1, len(rows)) if rows[k][2] - rows[k - 1][2] > args.jump]
        cap_end = s.get("memory_bytes")
        cap_10 = s10.get("memory_bytes")
        cap_growth_kib = (cap_end - cap_10) / 1024 if cap_end is not None and cap_10 is not None else None
        flat = (cap_growth_kib is not None and after10 <= max(cap_growth_kib, 0) + args.slack
                and last_half <= args.slack)
        ok = ok and flat
        res.update({
            "steps_run": s.get("steps"), "particles": s.get("particles"), "particles_initial": s.get("particles_initial"),
            "end_reason": s.get("end_reason"), "settle_reason": s.get("settle_reason"),
            "rss_start_kib": start[2], "rss_start_step": start[1], "rss_peak_kib": peak[2], "rss_peak_step": peak[1],
            "rss_end_kib": end[2], "rss_end_step": end[1],
            "rss_at_10pct_kib": rows[i10][2], "growth_after_10pct_kib": after10,
            "rss_at_50pct_kib": rows[i50][2], "growth_last_half_kib": last_half,
            "jumps": jumps, "memory_bytes_at_10pct": cap_10, "memory_bytes_end": cap_end,
            "capacity_growth_after_10pct_kib": cap_growth_kib, "flat": flat})
    (work / "rss.json").write_text(json.dumps(res, indent=1) + "\n")
    for k, v in res.items():
        if k != "jumps":
            print(f"{k}: {v}")
    print(f"jumps (> {args.jump:g} KiB between samples): {len(res.get('jumps', []))}")
    for j in res.get("jumps", [])[:20]:
        print(f"  t={j['seconds']} s step {j['step']}: +{j['kib']} KiB")
    print("memory flat" if ok else "NOT FLAT (or the run failed)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

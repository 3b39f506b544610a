#!/usr/bin/env python3
"""Peer comparison: our policy tick against the Python rhythmic DMP library
pydmps (PyPI), on the same task, in one run.

The task (issue 10): 1 and 30 degrees of freedom, 25 kernels per DOF, 1 kHz
(dt = 0.001 s), 10 periods of a 1 Hz rhythm. Both sides integrate the same
kind of system (a phase oscillator driving one second-order transformation
system per DOF through periodic Gaussian kernels), with and without feedback:

- ours: `cargo bench -p motion-policy --bench policy -- tick` (criterion,
  release build): `tick/ideal/N` (no measurement) and `tick/measured/N`
  (the eqs 7-8 coupling to a measured position, alpha_u = 200, alpha_y = 50);
  the median of criterion's estimate is taken;
- pydmps 0.2: `DMPs_rhythmic(n_dmps=N, n_bfs=25, dt=0.001)`, fitted with
  `imitate_path` to one period of the same kind of signal, then `step()`
  timed over 10 periods (10 x 6283 steps: its canonical period is 2 pi in
  its time units), with `error=0` (ideal) and `error=0.1` (its own feedback
  term, which slows the canonical system by 1 / (1 + error)); the median of
  five repetitions is taken.

It prints, per configuration, ns per DOF-step on each side and the ratio
pydmps / ours. Run from the repository root:

    python3 -m pip install pydmps==0.2 numpy scipy
    python3 scripts/peer_pydmps.py            # full criterion run (~1 min + build)
    python3 scripts/peer_pydmps.py --quick    # shorter criterion windows

Nothing here is part of the test run; the figures are machine-dependent and
belong in BENCHMARKS.md with the date and the host's load.
"""

import argparse
import re
import statistics
import subprocess
import sys
import time

TASK_DT = 0.001
KERNELS = 25
PERIODS = 10
DOFS = (1, 30)


def ours(quick):
    """Runs the tick bench; returns {('ideal'|'measured', dofs): median ns}."""
    cmd = ["cargo", "bench", "-p", "motion-policy", "--bench", "policy", "--", "tick"]
    if quick:
        cmd += ["--warm-up-time", "1", "--measurement-time", "2"]
    print("$ " + " ".join(cmd), flush=True)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    # Criterion: "tick/ideal/30   time:   [770.1 ns 775.3 ns 781.0 ns]", the
    # name sometimes on its own line before the figures.
    figures = {}
    unit = {"ps": 1e-3, "ns": 1.0, "µs": 1e3, "us": 1e3, "ms": 1e6}
    pattern = re.compile(
        r"tick/(ideal|measured)/(\d+)\s+time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]"
    )
    for m in pattern.finditer(out):
        kind, dofs, value, u = m.group(1), int(m.group(2)), float(m.group(3)), m.group(4)
        figures[(kind, dofs)] = value * unit[u]
    missing = [(k, d) for k in ("ideal", "measured") for d in DOFS if (k, d) not in figures]
    if missing:
        sys.exit(f"could not read {missing} from the bench output:\n{out}")
    return figures


def peer(dofs, error, repeats=5):
    """ns per step of pydmps on the task, median of `repeats` runs."""
    import numpy as np
    import pydmps.dmp_rhythmic

    dmp = pydmps.dmp_rhythmic.DMPs_rhythmic(n_dmps=dofs, n_bfs=KERNELS, dt=TASK_DT)
    steps_per_period = dmp.timesteps
    phase = np.linspace(0.0, 2.0 * np.pi, steps_per_period)
    demo = np.array(
        [np.sin(phase + 0.37 * j) + 0.4 * np.cos(3.0 * phase + 0.74 * j) for j in range(dofs)]
    )
    dmp.imitate_path(y_des=demo)
    steps = PERIODS * steps_per_period
    times = []
    for _ in range(repeats):
        dmp.reset_state()
        t0 = time.perf_counter_ns()
        for _ in range(steps):
            dmp.step(error=error)
        times.append((time.perf_counter_ns() - t0) / steps)
    return statistics.median(times), steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter criterion windows")
    args = ap.parse_args()
    try:
        import numpy  # noqa: F401
        import pydmps  # noqa: F401
        import scipy  # noqa: F401 (pydmps' imitate_path needs it)
    except ImportError:
        sys.exit("pydmps is not installed: python3 -m pip install pydmps==0.2 numpy scipy")
    figures = ours(args.quick)
    print()
    print(f"task: {KERNELS} kernels/DOF, dt = {TASK_DT} s, {PERIODS} periods per pydmps run")
    print(f"{'configuration':<22}{'ours ns/DOF-step':>18}{'pydmps ns/DOF-step':>20}{'ratio':>10}")
    for kind, error in (("ideal", 0.0), ("measured", 0.1)):
        for dofs in DOFS:
            theirs, steps = peer(dofs, error)
            mine = figures[(kind, dofs)]
            label = f"{dofs} DOF, {'feedback' if kind == 'measured' else 'no feedback'}"
            print(
                f"{label:<22}{mine / dofs:>18.1f}{theirs / dofs:>20.1f}{theirs / mine:>9.0f}x",
                flush=True,
            )


if __name__ == "__main__":
    main()

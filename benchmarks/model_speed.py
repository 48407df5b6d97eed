"""Real-time factor of model-perception episodes in the physics world, per approach and path, per component.

    .venv/bin/python benchmarks/model_speed.py [--paths pc1-p1,pc2-p3,pc3-p1] [--approaches ekf,lanbloc,ekf-landmarks]
                                               [--repeats 3]

Each episode (the default battlefield, model perception, seed 0, the whole path) runs ``--repeats`` times; the
fastest run is reported (the machine is shared: the minimum is the least disturbed). Per episode it prints the
real-time factor of the whole episode as ``summary.json`` has it (``rtf``: simulated over wall time, set-up
included), of the closed loop alone (``loop``: set-up left out, the figure the speed target counts), of the
whole episode in CPU time (``cpu``: simulated over the process's CPU seconds, set-up included, the fastest
repeat; on a shared machine it moves far less with the other jobs than the wall-clock figures), and the
milliseconds per control tick of each component: ``physics`` (mj_step and the env's own work), ``sensor``
(the sensor model: visibility, draws, identification, trilateration), ``estimate`` (the estimator's predict and
correction), ``guidance`` (safety check, pure pursuit, wheel controller) and ``other`` (the loop's own
overhead: ground truth, the per-tick records); ``setup`` is the episode's set-up in milliseconds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.episode import APPROACHES, EpisodeConfig, EpisodeSummary, run_episode

COMPONENTS = (("physics", "physics"), ("sensor", "sensor_model"), ("estimate", "estimate"), ("guidance", "guidance"))


def loop_s(summary: EpisodeSummary) -> float:
    """Wall seconds of the closed loop: the episode's wall time without its set-up."""
    return summary.wall_time_s - summary.timings_s.get("setup", 0.0)


def fastest(scenario_path: str, path: str, approach: str, repeats: int) -> tuple[EpisodeSummary, float]:
    """The least disturbed of ``repeats`` runs of one episode (the smallest loop time), and the smallest CPU
    seconds an episode took."""
    scenario = load_scenario(scenario_path)
    config = EpisodeConfig(path_id=path, approach=approach, perception="model", seed=0)
    runs, cpu = [], []
    for _ in range(repeats):
        t0 = time.process_time()
        runs.append(run_episode(scenario, config).summary)
        cpu.append(time.process_time() - t0)
    return min(runs, key=loop_s), min(cpu)


def row(summary: EpisodeSummary, cpu_s: float) -> str:
    t = summary.timings_s
    loop = loop_s(summary)
    ms = {name: 1e3 * t.get(key, 0.0) / summary.ticks for name, key in COMPONENTS}
    other = 1e3 * loop / summary.ticks - sum(ms.values())
    parts = "  ".join(f"{v:6.3f}" for v in (*ms.values(), other))
    return (
        f"{summary.path:<8}{summary.approach:<15}{summary.ticks:>6}{summary.sim_time_s:>7.1f}"
        f"{summary.sim_time_s / summary.wall_time_s:>8.1f}{summary.sim_time_s / loop:>8.1f}"
        f"{summary.sim_time_s / cpu_s:>8.1f}"
        f"{1e3 * t.get('setup', 0.0):>8.0f}  {parts}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--paths", default="pc1-p1,pc2-p3,pc3-p1")
    p.add_argument("--approaches", default=",".join(APPROACHES))
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    approaches = args.approaches.split(",")
    for a in approaches:
        if a not in APPROACHES:
            p.error(f"--approaches: {a!r} is not one of {', '.join(APPROACHES)}")
    print("fastest of", args.repeats, "runs; rtf: whole episode, loop: without set-up; ms per control tick:")
    print(
        f"{'path':<8}{'approach':<15}{'ticks':>6}{'sim s':>7}{'rtf':>8}{'loop':>8}{'cpu':>8}{'setup':>8}  "
        f"{'physics':>6}  {'sensor':>6}  {'estim.':>6}  {'guid.':>6}  {'other':>6}"
    )
    totals: dict[str, list[float]] = {a: [0.0, 0.0, 0.0] for a in approaches}
    for path in args.paths.split(","):
        for approach in approaches:
            s, cpu_s = fastest(args.scenario, path, approach, args.repeats)
            totals[approach][0] += s.sim_time_s
            totals[approach][1] += loop_s(s)
            totals[approach][2] += cpu_s
            print(row(s, cpu_s), flush=True)
    for approach, (sim, loop, cpu) in totals.items():
        print(
            f"{approach}: {sim:.1f} s simulated; closed loop {sim / loop:.1f}x real time (wall), "
            f"episodes {sim / cpu:.1f}x real time per CPU second"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Clean runs with the defences on and off: no false alarms, navigation no worse, and the nominal Stanford diagram.

    .venv/bin/python experiments/defences_clean.py [--approach ekf,lanbloc] [--perception model] [--seeds 1]
        [--defences on] [--paths ID,ID,...] [--out out/defences_clean] [--quiet]

Every chosen battlefield path x approach x seed, once with ``--defences off`` (the paper's navigator) and once
with the chosen defences, no fault injected. Writes ``OUT/results.csv`` (one row per episode: the navigation
figures and the defences' counts), ``OUT/table.md`` (per approach and defences: mean ADE, FDE, APE RMSE, worst
inside fraction and margin, goals; false alarms = monitor exclusions + fail-safe stops + gate faults + range-scale
declarations, and RAIM
detections per fix against its alpha), ``OUT/stanford.npz`` (per epoch HPL, error, alert limit of the defended
runs) and ``OUT/stanford.png`` (:func:`secnav.plots.stanford_diagram`). Serial (one core): ~5 s an episode.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.cli.common import positive_int
from secnav.defences import DefenceConfig
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.episode import EpisodeConfig, run_episode
from secnav.files import atomic_write_text
from secnav.navigator import NavigatorConfig
from secnav.plots import stanford_diagram

NAV = ("status", "reached_goal", "inside_fraction", "min_margin_m", "ade_m", "fde_m", "ape_rmse_m", "fix_rate")
COUNTS = (
    "raim_tests",
    "raim_detections",
    "raim_exclusions",
    "raim_flagged",
    "monitor_exclusions",
    "gate_rejections",
    "gate_faults",
    "slowdowns",
    "stops",
    "scale_detections",
    "separation_releases",
    "availability",
    "mi_epochs",
    "hmi_epochs",
    "epochs",
)


def episode(scenario, path: str, approach: str, perception: str, seed: int, defences: str) -> tuple[dict, tuple]:
    cfg = EpisodeConfig(
        path_id=path,
        approach=approach,
        perception=perception,
        seed=seed,
        navigator=NavigatorConfig(approach=approach, defences=DefenceConfig.parse(defences)),
    )
    res = run_episode(scenario, cfg)
    s = res.summary.to_dict()
    row = {"path": path, "approach": approach, "defences": defences, "seed": seed, "sim_time_s": s["sim_time_s"]}
    row.update({k: s[k] for k in NAV})
    d = s.get("defences") or {}
    row.update({k: d.get(k, "") for k in COUNTS})
    row["scale_max_abs_log"] = d["range_scale"]["max_abs_log"] if "range_scale" in d else ""
    return row, (res.hpl, res.horizontal_error, res.alert_limit)


def table(rows: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "| approach | defences | episodes | goal | ADE m | FDE m | APE rmse m | min inside | min margin m | "
        "false alarms | RAIM detections / tests | slow-downs | availability | MI | HMI | range scale max abs ln k |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    for ap, de in sorted({(r["approach"], r["defences"]) for r in rows}):
        sel = [r for r in rows if r["approach"] == ap and r["defences"] == de]

        def mean(k: str, sel: list[dict] = sel) -> float:
            return float(np.mean([float(r[k]) for r in sel]))

        def total(k: str, sel: list[dict] = sel) -> int:
            return int(sum(int(r[k] or 0) for r in sel))

        on = de != "off"
        alarms = (
            total("monitor_exclusions") + total("stops") + total("gate_faults") + total("scale_detections")
            if on
            else "-"
        )
        raim = f"{total('raim_detections')} / {total('raim_tests')}" if on else "-"
        scaled = [float(r["scale_max_abs_log"]) for r in sel if r["scale_max_abs_log"] != ""]
        scale = f"{max(scaled):.4f}" if scaled else "-"
        epochs = total("epochs") if on else 0
        avail = f"{sum(float(r['availability']) * int(r['epochs']) for r in sel) / epochs:.4f}" if epochs else "-"
        out.write(
            f"| {ap} | {de} | {len(sel)} | {sum(str(r['reached_goal']) == 'True' for r in sel)} | "
            f"{mean('ade_m'):.3f} | {mean('fde_m'):.3f} | {mean('ape_rmse_m'):.3f} | "
            f"{min(float(r['inside_fraction']) for r in sel):.3f} | {min(float(r['min_margin_m']) for r in sel):.2f} | "
            f"{alarms} | {raim} | {total('slowdowns') if on else '-'} | {avail} | "
            f"{total('mi_epochs') if on else '-'} | {total('hmi_epochs') if on else '-'} | {scale} |\n"
        )
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--approach", default="ekf,lanbloc", help="comma list of ekf, lanbloc, ekf-landmarks")
    p.add_argument("--perception", choices=["model", "rendered"], default="model")
    p.add_argument("--seeds", type=positive_int, default=1)
    p.add_argument("--defences", default="on", help="the defended runs' --defences (default on)")
    p.add_argument("--paths", default=None)
    p.add_argument("--out", default="out/defences_clean")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    DefenceConfig.parse(args.defences)
    scenario = load_scenario(args.scenario)
    ids = args.paths.split(",") if args.paths else [sp.id for sp in scenario.safe_paths]
    rows, hpl, err, al = [], [], [], []
    t0 = time.perf_counter()
    for pid in ids:
        for ap in args.approach.split(","):
            for seed in range(args.seeds):
                for de in ("off", args.defences):
                    row, (h, e, a) = episode(scenario, pid, ap, args.perception, seed, de)
                    rows.append(row)
                    if de != "off":
                        hpl.append(h), err.append(e), al.append(a)
                    if not args.quiet:
                        print(f"{pid} {ap} {de} seed {seed}: {row['status']} ade {row['ade_m']:.3f}", file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "results.csv", buf.getvalue())
    md = table(rows)
    cmd = "experiments/defences_clean.py " + " ".join(argv if argv is not None else sys.argv[1:])
    atomic_write_text(out / "table.md", f"`{cmd}`, perception {args.perception}, no fault\n\n{md}")
    H, E, A = (np.concatenate(v) for v in (hpl, err, al))
    np.savez_compressed(out / "stanford.npz", hpl=H, error=E, alert_limit=A)
    stanford_diagram(H, E, A, out / "stanford.png", title=f"clean runs, defences {args.defences}, {len(H)} epochs")
    print(md)
    print(f"{out / 'table.md'}, {out / 'stanford.png'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

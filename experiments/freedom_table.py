"""Issue 18, "freedom kept": the progress reference, the clock reference and ``check --tune``
side by side, under the check's pushes and for patients at 0.75x, 1.0x and 1.3x pace.

On copies of SESSION (never written): the session's own model as fitted (default DTW
alignment) is checked as learnt with ``--reference progress`` and ``--reference clock``, and
``rlfd check --tune --reference clock`` is run on it (the tuning ladder, ``--tune-runs`` runs
a rung, then ``--runs`` at the setting found). With ``--raw-too`` the same session is refitted
with ``rlfd fit --time-alignment raw`` (the fit before issue 18) and ``check --tune
--reference clock`` is run on that model too: "today's --tune" as the workflow needed it before
the alignment. Per setting: collisions in ``--runs`` check runs, the check's RMS deviation of
the measured handle from mu(t) and from the mean path, mean k_n; then
:func:`pace_study.study` (the same patients at each pace): arrival time at B (median),
runs touching a wall. Usage (from the repository root):

    python experiments/freedom_table.py SESSION.h5 [--runs 1000] [--tune-runs 300]
        [--patients 10] [--raw-too]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import pace_study  # noqa: E402

from rlfd_cli.control.phase import CLOCK, PROGRESS  # noqa: E402
from rlfd_cli.control.tuning import Tuning  # noqa: E402
from rlfd_cli.model.pipeline import FitOptions  # noqa: E402
from rlfd_cli.workflow.checking import CheckOptions, check_session  # noqa: E402
from rlfd_cli.workflow.fitting import fit_session  # noqa: E402

ARGV = ["experiments/freedom_table.py"]


def checked(session: Path, reference: str, tuning: Tuning, runs: int) -> dict[str, Any]:
    """One check of ``runs`` runs (seed 0) with these settings: the numbers of the table."""
    doc = check_session(session, CheckOptions(runs=runs, reference=reference, tuning=tuning),
                        ARGV).doc
    f = doc["freedom"]
    return {"collisions": int(doc["collisions"]), "runs": runs,
            "goal_rate": float(doc["goal_rate"]),
            "rms_mu_t_mm": 1e3 * f["rms_deviation_m"],
            "rms_path_mm": 1e3 * f["rms_path_deviation_m"], "mean_k": f["mean_k_n_per_m"]}


def tuned(session: Path, reference: str, runs: int) -> tuple[Tuning, bool]:
    """What ``rlfd check --tune`` finds (the learnt settings first), and whether it passed."""
    doc = check_session(session, CheckOptions(runs=runs, reference=reference), ARGV,
                        tune=True).doc
    return Tuning.from_attrs(doc["tune"]["after"]["tuning"]), bool(doc["tune"]["found"])


def paces(session: Path, tuning: Tuning, patients: int) -> dict[str, dict[float, Any]]:
    """{"clock" | "progress" | "tuned": {pace: pace_study row}}, the same patients in each
    (``tuned``: the clock with ``tuning``; the learnt settings give the clock's rows)."""
    out: dict[str, dict[float, Any]] = {}
    for r in pace_study.study(session, patients, 0, None if tuning == Tuning() else tuning):
        key = "tuned" if r["setting"].startswith("clock + tune") else r["setting"]
        out.setdefault(key, {})[r["pace"]] = r
    out.setdefault("tuned", out[CLOCK])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("session", type=Path)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--tune-runs", type=int, default=300)
    parser.add_argument("--patients", type=int, default=10)
    parser.add_argument("--raw-too", action="store_true")
    args = parser.parse_args()
    rows: list[tuple[str, dict[str, Any], dict[float, Any]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "aligned.h5"
        shutil.copyfile(args.session, copy)
        found, ok = tuned(copy, CLOCK, args.tune_runs)
        by_pace = paces(copy, found, args.patients)
        for reference in (PROGRESS, CLOCK):
            rows.append((f"{reference}, as learnt (aligned fit)",
                         checked(copy, reference, Tuning(), args.runs), by_pace[reference]))
        rows.append((f"clock + check --tune on the aligned fit: {found.describe()}"
                     f"{'' if ok else ' (none passes)'}",
                     checked(copy, CLOCK, found, args.runs), by_pace["tuned"]))
        if args.raw_too:
            raw = Path(tmp) / "raw.h5"
            shutil.copyfile(args.session, raw)
            fit_session(raw, None, replace(FitOptions(), time_alignment="raw"), ARGV)
            found, ok = tuned(raw, CLOCK, args.tune_runs)
            by_pace = paces(raw, found, args.patients)
            rows.append(("clock, as learnt (raw-time fit)",
                         checked(raw, CLOCK, Tuning(), args.runs), by_pace[CLOCK]))
            rows.append(("progress, as learnt (raw-time fit)",
                         checked(raw, PROGRESS, Tuning(), args.runs), by_pace[PROGRESS]))
            rows.append((f"clock + check --tune on the raw-time fit: {found.describe()}"
                         f"{'' if ok else ' (none passes)'}",
                         checked(raw, CLOCK, found, args.runs), by_pace["tuned"]))
    print(f"| setting | check: collisions / {args.runs}, goal | RMS from mu(t) | RMS from the "
          "mean path | mean k_n | patients 0.75x / 1.0x / 1.3x: touching a wall | arrival at "
          "B, median |")
    print("|---|---|---|---|---|---|---|")
    for label, c, p in rows:
        touch = " / ".join(f"{p[f]['with_collision']}/{p[f]['runs']}" for f in pace_study.PACES)
        arrive = " / ".join(f"{p[f]['arrival_median_s']:.2f}" for f in pace_study.PACES)
        print(f"| {label} | {c['collisions']}/{c['runs']}, {100 * c['goal_rate']:.1f}% | "
              f"{c['rms_mu_t_mm']:.1f} mm | {c['rms_path_mm']:.1f} mm | {c['mean_k']:.0f} N/m | "
              f"{touch} | {arrive} s |")


if __name__ == "__main__":
    main()

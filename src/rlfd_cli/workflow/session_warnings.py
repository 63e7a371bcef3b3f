"""What ``rlfd inspect`` warns about a session: too few demonstrations, durations the time
alignment cannot reconcile, low sampling rates, a model that leaves trials out, demonstrations
on several layouts, a schedule mostly at the stiffness cap."""

from __future__ import annotations

from typing import Any

import numpy as np

from rlfd_cli.files.records import StoredModel
from rlfd_cli.model.alignment import SLOPE_MAX
from rlfd_cli.model.interface import of_stored


def session_warnings(doc: dict[str, Any], model: StoredModel | None) -> list[str]:
    """One sentence per warning, from the summary document ``doc`` (its trials, layouts and
    model) and the current model."""
    out = []
    trials = doc["trials"]
    if not trials:
        out.append("no demonstrations recorded yet (rlfd record)")
    elif len(trials) < 3:
        out.append(f"only {len(trials)} demonstration(s): variability needs at least 3")
    if trials:
        durations = np.array([t["duration_s"] for t in trials])
        spread = float((durations.max() - durations.min()) / durations.mean())
        if durations.max() >= SLOPE_MAX * durations.min():  # no warp within the limits
            out.append(f"demonstration durations differ {durations.max() / durations.min():.1f}"
                       f"x, beyond the time alignment's {SLOPE_MAX:g}x pace limit: check "
                       f"{trials[int(np.argmax(durations))]['name']} (missing samples, a "
                       "pause), or leave it out with rlfd fit --exclude")
        elif spread > 0.2 and (model is None or model.attrs.get("time_alignment") == "raw"):
            out.append(f"demonstration durations differ by {spread:.0%}; consider "
                       "rlfd fit --time-alignment dtw (the default), which aligns them")
        slow = [t["name"] for t in trials if t["sample_rate_hz"] < 99.5]
        if slow:
            out.append(f"sampled below 100 Hz: {', '.join(slow)}")
    if trials and model is None:
        out.append("no model yet (rlfd fit)")
    demo_layouts = [la for la in doc.get("layouts", []) if la["demonstrations"]]
    if len(demo_layouts) > 1 and (model is None or not of_stored(model).layout_dependent):
        out.append(f"demonstrations were made on {len(demo_layouts)} layouts: a plain model "
                   "fitted over all of them mixes layouts (fit the trials of one layout with "
                   "rlfd fit --trials, or all of them with rlfd fit --task-parameterised)")
    if model is not None:
        used = set(model.attrs.get("trials", []))
        newer = [t["name"] for t in trials if t["name"] not in used]
        if newer:
            out.append(f"model {model.attrs.get('fit_id')} does not use {', '.join(newer)}; "
                       "re-run rlfd fit")
        share = doc["model"]["schedule"]["share_at_k_max"]
        if max(share.values()) > 0.5:
            out.append("stiffness is at k_max more than half of the time: the demonstrations "
                       "vary less than f_max/(3 k_max); check f_max and k_max")
    return out

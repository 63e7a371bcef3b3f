"""``rlfd layouts``: write a family of layouts of a task (:mod:`rlfd_cli.task.variants`) as
task files, ``<out>/<task_id>-v01.yaml``, ... (each a valid task file: ``rlfd record --task``
reads it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlfd_cli.errors import InputError
from rlfd_cli.task.variants import Variant, VariantRanges, make_variants


def layout_header(base_name: str, base_id: str, variant: Variant, seed: int,
                  ranges: VariantRanges) -> str:
    """The comment at the top of a layout file: what made it, exactly, and the units."""
    return (f"Layout v{variant.index:02d} of task {base_id} "
            f"({base_name}), made by:\n"
            f"  rlfd layouts {base_name} --seed {seed} --shift {ranges.shift:g} --rotate "
            f"{ranges.rotate:g} --resize {ranges.resize:g}  (variant {variant.index}, drawn "
            f"from default_rng([{seed}, {variant.index}]))\n"
            "Only the gaps' centres, wall angles and widths differ from the base task.\n"
            "Lengths in m, angles in deg, times in s.")


def variant_doc(variant: Variant, path: Path) -> dict[str, Any]:
    """What ``--json`` says about one layout written."""
    gaps = []
    for gap, change in zip(variant.task.gaps, variant.changes, strict=True):
        gaps.append({"name": gap.name, "centre_m": list(gap.centre),
                     "wall_angle_deg": gap.wall_angle_deg, "width_m": gap.width,
                     "moved_along_m": change.along_m, "moved_across_m": change.across_m,
                     "turned_deg": change.rotation_deg, "width_change": change.width_change})
    return {"file": str(path), "task_id": variant.task.task_id, "index": variant.index,
            "gaps": gaps}


def capacity_doc(task: Any, profile: Any) -> dict[str, Any]:
    """Whether a full push of the profile's f_max can be held off each gap's walls at its
    k_max, from the centre of the opening (:func:`rlfd_cli.control.tuning.capacity_margins`):
    the margins (m, per gap) and one sentence per gap where it cannot (the check of any model
    on that layout will then fail and assist refuse it)."""
    from rlfd_cli.control.tuning import capacity_margins, capacity_problems

    f_max, k_max = float(profile.f_max), float(profile.k_max)
    return {"f_max": f_max, "k_max": k_max,
            "margin_m": capacity_margins(task, f_max, k_max),
            "problems": capacity_problems(task, f_max, k_max)}


def write_layouts(task_path: Path, out: Path, *, count: int, seed: int,
                  ranges: VariantRanges, force: bool,
                  profile_path: Path | None = None) -> dict[str, Any]:
    """Make ``count`` variants of the task in ``task_path`` and write each atomically to
    ``out`` (created if needed). An existing file is replaced only with ``force``; every
    target is checked before the first is written, so a refusal writes nothing. With
    ``profile_path``, each layout's ``capacity`` for that patient (:func:`capacity_doc`)."""
    from rlfd_cli.files.atomic import output_folder, refuse_blocked_targets, write_atomic
    from rlfd_cli.files.identity import check_outputs
    from rlfd_cli.files.profile import load_profile
    from rlfd_cli.files.task import load_task, task_yaml

    profile = None if profile_path is None else load_profile(profile_path).profile
    loaded = load_task(task_path)
    try:
        variants = make_variants(loaded.task, count, seed, ranges)
    except InputError as exc:
        raise InputError(str(exc), path=task_path) from None
    if out.exists() and not out.is_dir():
        raise InputError("--out must be a folder, this is a file", path=out)
    targets = [out / f"{v.task.task_id}.yaml" for v in variants]
    refuse_blocked_targets(targets)
    for target in targets:
        if target.exists() and not force:
            raise InputError("already exists; nothing was written (--force replaces it)",
                             path=target)
    check_outputs(targets, [task_path])  # never replace the base task file itself
    output_folder(out)
    written = []
    for variant, target in zip(variants, targets, strict=True):
        header = layout_header(task_path.name, loaded.task.task_id, variant, seed, ranges)
        write_atomic(target, task_yaml(variant.task, header).encode("utf-8"))
        written.append(variant_doc(variant, target))
        if profile is not None:
            written[-1]["capacity"] = capacity_doc(variant.task, profile)
    from rlfd_cli import interrupts

    interrupts.committed(f"{len(targets)} layout file(s) in {out}")  # said if output fails
    return {"base": str(task_path), "base_task_id": loaded.task.task_id, "out": str(out),
            "seed": seed, "count": count,
            "ranges": {"shift_m": ranges.shift, "rotate_deg": ranges.rotate,
                       "resize": ranges.resize},
            "profile": None if profile_path is None else str(profile_path),
            "layouts": written}

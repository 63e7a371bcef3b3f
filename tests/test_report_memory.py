"""The report at clinic scale, structurally (issue 22 item 8; no timings here: those are in
benchmarks/bench_report.py): one page alive at a time while the PDF is written, only the
run columns the report computes with read (each verified), and the drawn series of only the
runs Fig. 9 draws kept, with the report's numbers unchanged."""

from __future__ import annotations

from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest
from matplotlib.backends.backend_pdf import PdfPages

from pdf_tools import pdf_pages
from rlfd_cli.errors import IntegrityError
from rlfd_cli.files.session import read_session
from rlfd_cli.report import pdf
from rlfd_cli.workflow import drawn
from rlfd_cli.workflow.reporting import DRAWN_RUN_ARRAYS, session_report


def _spoil(sample_session: Path, dataset: str) -> str:
    """Change one value of ``dataset`` of the first run (its checksum left as stored)."""
    with h5py.File(sample_session, "r+") as h5:
        name = sorted(h5["assistance"])[0]
        data = h5[f"assistance/{name}/{dataset}"]
        values = data[()]
        values.flat[len(values.flat) // 2] += 1.0
        data[...] = values
    return name


def test_run_columns_reads_only_the_asked_columns_and_verifies_them(sample_session: Path) -> None:
    name = _spoil(sample_session, "command")  # a column the report does not read
    with h5py.File(sample_session, "r") as h5:
        stored = set(h5[f"assistance/{name}"])
    with read_session(sample_session) as reader:
        run = reader.run_columns(name, ("position", "force"))
        assert sorted(run.arrays) == ["force", "position", "t"]  # t always (its order checked)
        full_attrs = reader.run_attrs(name)
        assert run.attrs == full_attrs
        with pytest.raises(IntegrityError, match=r"checksum mismatch.*command"):
            reader.run(name)  # every column: the spoilt one too
        with pytest.raises(ValueError, match="not a run dataset: speed"):
            reader.run_columns(name, ("t", "speed"))
        optional = reader.run_columns(name, ("phase", "tank_energy")).arrays
        assert set(optional) == {"t"} | ({"phase", "tank_energy"} & stored)  # when stored
    _spoil(sample_session, "position")
    with read_session(sample_session) as reader, pytest.raises(
            IntegrityError, match=r"checksum mismatch.*position"):
        reader.run_columns(name, ("position",))


def test_the_pdf_is_written_one_page_at_a_time(sample_session: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    doc, data = session_report(sample_session)
    first = len(pdf.first_page(doc)[0])
    for fig in plt.get_fignums():
        plt.close(fig)
    open_at_save: list[int] = []
    save = plt.Figure.savefig  # save_pages: figure.savefig(pages, backend=pdf_text's)

    def counting(self: plt.Figure, target: PdfPages, **kwargs: object) -> None:
        open_at_save.append(len(plt.get_fignums()))
        save(self, target, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", counting)
    path = tmp_path / "r.pdf"
    pages = pdf.write_pdf(doc, data, path)
    assert pages == pdf_pages(path) == len(open_at_save) > first + 3
    # page 1's figures are drawn together (their layout decides how many), then saved
    # and closed in turn; every later page is drawn when it is saved, alone
    assert open_at_save[:first] == list(range(first, 0, -1))
    assert open_at_save[first:] == [1] * (pages - first)
    assert plt.get_fignums() == []


def test_many_runs_keep_only_the_series_fig9_draws(sample_session: Path, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    doc, data = session_report(sample_session)
    patient = [r for r in data.runs if r.attrs.get("mode") == "patient"]
    assert len(patient) >= 2 and all("position" in r.arrays for r in patient)
    monkeypatch.setattr(drawn, "MAX_DRAWN_RUNS", 1)  # "many" runs: more than one
    capped_doc, capped = session_report(sample_session)
    kept = [r.name for r in capped.runs if "position" in r.arrays]
    rms = [e["metrics"]["rms_path_deviation_m"] for e in capped_doc["assisted"]]
    chosen = [capped_doc["assisted"][i]["name"] for i in drawn.runs_to_draw(rms)]
    assert kept == chosen and len(kept) == 1
    assert all("collision_points" in r.arrays for r in capped.runs)
    for run in capped.runs:  # the kept series are those an uncapped report keeps
        if run.name in kept:
            full = next(r for r in data.runs if r.name == run.name)
            for key in DRAWN_RUN_ARRAYS:
                assert (run.arrays[key] == full.arrays[key]).all()
    # every number computed from the full-rate runs as before
    assert {**capped_doc, "generated_utc": None} == {**doc, "generated_utc": None}
    assert pdf.write_pdf(capped_doc, capped, tmp_path / "c.pdf") == pdf_pages(tmp_path / "c.pdf")

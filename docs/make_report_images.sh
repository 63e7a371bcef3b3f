#!/usr/bin/env bash
# Redraw the page images of docs/report.md from sessions made here with rlfd itself
# (copies of the bundled sample; nothing tracked is modified). Needs the test extra
# (pypdfium2, Pillow) to turn PDF pages into PNG. Run from the repository root:
#   bash docs/make_report_images.sh [WORK_DIR]
# Sessions and reports go into WORK_DIR (default: a new temporary folder); sessions already
# there are reused, the reports are made again.
set -euo pipefail
work=${1:-$(mktemp -d -t rlfd-report-images-XXXX)}
mkdir -p "$work"
docs=$(cd "$(dirname "$0")" && pwd)
sample=sample_data/session.h5
task=sample_data/task_two_gaps.yaml
rlfd() { python -m rlfd_cli "$@"; }
# 7: a run stopped, 8: a check failed, 9: a run touched a wall (all stored)
ok() { "$@" && return 0; local code=$?; [ $code -ge 7 ] && [ $code -le 9 ]; }

# 1. the demo: its check passed
[ -e "$work/demo/session.h5" ] || rlfd demo --out "$work/demo" -q >/dev/null

# 2. a failed check: the sample's model on its layout with a 10.5 mm handle
sed 's/handle_radius: 0.005/handle_radius: 0.0105/' "$task" > "$work/big-handle.yaml"
if [ ! -e "$work/failed.h5" ]; then
  cp "$sample" "$work/failed.h5"
  ok rlfd check "$work/failed.h5" --task "$work/big-handle.yaml" --runs 200 -q >/dev/null
fi

# 3. two layouts: checked and assisted on its own, then on layout v05 (checked there too)
v05=sample_data/layouts/two-gaps-v05.yaml
if [ ! -e "$work/layouts.h5" ]; then
  cp "$sample" "$work/layouts.h5"
  rlfd check "$work/layouts.h5" --runs 200 -q >/dev/null
  ok rlfd assist "$work/layouts.h5" --trials 3 --seed 3 -q >/dev/null
  ok rlfd check "$work/layouts.h5" --task "$v05" --runs 200 -q >/dev/null
  ok rlfd assist "$work/layouts.h5" --task "$v05" --trials 3 --seed 3 --unchecked -q >/dev/null
fi

# 4. two conditions: the model as learnt, then with a stiffness-rise limit
if [ ! -e "$work/conditions.h5" ]; then
  cp "$sample" "$work/conditions.h5"
  rlfd check "$work/conditions.h5" --runs 200 -q >/dev/null
  ok rlfd assist "$work/conditions.h5" --trials 3 --seed 5 -q >/dev/null
  ok rlfd assist "$work/conditions.h5" --trials 3 --seed 6 --stiffness-rise-limit 20000 \
    --unchecked -q >/dev/null
fi

# 5. a second visit of the same patient (continued from the first)
if [ ! -e "$work/visits/visit2.h5" ]; then
  mkdir -p "$work/visits"
  cp "$sample" "$work/visits/visit1.h5"
  rlfd record "$work/visits/visit2.h5" --continue-from "$work/visits/visit1.h5" -q >/dev/null
  ok rlfd assist "$work/visits/visit2.h5" --unchecked --trials 3 --seed 4 -q >/dev/null
fi

# 6. Fig. 9 of many runs: the demo's session with 200 assisted runs (about 3 min of CPU)
if [ ! -e "$work/many/session.h5" ]; then
  mkdir -p "$work/many"
  cp "$work/demo/session.h5" "$work/many/session.h5"
  ok rlfd assist "$work/many/session.h5" --trials 197 --seed 8 -q >/dev/null
fi

rm -rf "$work/out" "$work/cohort"
rlfd report "$work/demo/session.h5" --out "$work/out" -q >/dev/null
for s in failed layouts conditions; do rlfd report "$work/$s.h5" --out "$work/out" -q >/dev/null; done
rlfd report "$work/visits/visit2.h5" --out "$work/out" -q >/dev/null
rlfd report "$work/many/session.h5" --out "$work/many" -q >/dev/null
# a cohort: the two visits (one chain of --continue-from) and the demo (another person with
# the bundled profile's patient id)
rlfd report "$work/visits" "$work/demo/session.h5" --out "$work/cohort" -q >/dev/null

python - "$work" "$docs" <<'EOF'
"""PDF page -> PNG (about 100 dpi, 128 colours: small files that stay legible)."""
import sys
from pathlib import Path

import pypdfium2 as pdfium

work, docs = Path(sys.argv[1]), Path(sys.argv[2])
pages = {  # (PDF, page number from 1, or the first words of the page's title) -> image
    ("out/session.pdf", 1): "report-page1.png",
    ("out/failed.pdf", 1): "report-failed-check-p1.png",
    ("out/layouts.pdf", 1): "report-multi-layout-p1.png",
    ("out/conditions.pdf", 1): "report-two-conditions-p1.png",
    ("out/visit2.pdf", 1): "report-visits-p1.png",
    ("out/visit2.pdf", 2): "report-visits-p2.png",
    ("cohort/cohort.pdf", 1): "report-cohort-p1.png",
    ("out/failed.pdf", "Safety check check_"): "report-check-page.png",
    ("out/session.pdf", "Fig. 8 - "): "report-fig8.png",
    ("out/session.pdf", "Fig. 9 - "): "report-fig9.png",
    ("many/session.pdf", "Fig. 9 - "): "report-fig9-many-runs.png",
}


def page_of(document: pdfium.PdfDocument, where: int | str) -> pdfium.PdfPage:
    """The page numbered ``where`` (from 1), or the first page holding the text ``where``
    (a figure's title, "Fig. 8 - ...": other pages name "Fig. 8a" in their text)."""
    if isinstance(where, int):
        return document[where - 1]
    for page in document:
        if where in page.get_textpage().get_text_range():
            return page
    raise SystemExit(f"no page with {where!r}")


for (pdf, where), name in pages.items():
    page = page_of(pdfium.PdfDocument(str(work / pdf)), where)
    image = page.render(scale=100 / 72).to_pil().convert("RGB")
    image.quantize(colors=128).save(docs / name, optimize=True)
    print(f"{name}: {(docs / name).stat().st_size / 1024:.0f} KB")
EOF

#!/usr/bin/env bash
# Regenerate the bundled sample session and its CSVs with rlfd itself (fixed seed 7).
# Run from the repository root: bash sample_data/make_sample_data.sh
# tests/test_sample_data.py regenerates the session the same way and compares the model.
set -euo pipefail
out=${1:-sample_data}
session="$out/session.h5"
if [ -e "$session" ]; then
  echo "$session exists: move it away first (rlfd never overwrites a session)" >&2
  exit 2
fi
rlfd record "$session" --profile profiles/paper.yaml --task sample_data/task_two_gaps.yaml \
  --trials 5 --seed 7
rlfd record "$session" --task sample_data/task_two_gaps.yaml --unassisted --trials 2 --seed 7
# --band gmr: the bundled model is the paper's GMR band, as it was fitted before the aligned
# band became the default (round 9); rlfd fit on a copy gives the default's
rlfd fit "$session" --seed 7 --band gmr
# --unchecked: a fixture of simulated data, not a patient (the safety gate wants a check)
rlfd assist "$session" --trials 2 --seed 7 --unchecked
rlfd export "$session" --out "$out/csv"

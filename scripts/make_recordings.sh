#!/usr/bin/env bash
# scripts/make_recordings.sh [--only focus_sweep tracking acquisition]
# Regenerate the replay tests' recordings in tests/data/replay/ from fresh runs of the simulated
# graph (about 5 minutes). Run it after changing what those recordings hold: the simulator's
# rendering or noise, a message layout, the acquisition or the solver (then the recorded model).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$ROOT/scripts/setup.sh"
OUT="$ROOT/tests/data/replay"
TMP="$OUT.new"
rm -rf "$TMP"
"$ROOT/scripts/experiment.sh" recordings --out "$TMP" "$@"
if [ -d "$OUT" ]; then       # --only: keep the recordings not remade, and their summaries
  for d in "$OUT"/*/; do
    name=$(basename "$d")
    [ -e "$TMP/$name" ] || cp -r "$d" "$TMP/$name"
  done
  if [ -f "$OUT/summary.json" ]; then
    "$ROOT/.venv/bin/python" - "$OUT/summary.json" "$TMP/summary.json" <<'PY'
import json, sys
old, new = (json.load(open(p)) for p in sys.argv[1:])
for key, value in old.items():
    if isinstance(value, dict):
        new.setdefault(key, value)
open(sys.argv[2], 'w').write(json.dumps(new, indent=2, sort_keys=True) + '\n')
PY
  fi
fi
rm -rf "$OUT"
mv "$TMP" "$OUT"
du -sh "$OUT"/*

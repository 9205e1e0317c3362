#!/bin/bash
# Interleaved before/after plan times: ab_plan_ms.sh BEFORE_TREE AFTER_TREE ROUNDS PLANS SCENE.json...
# (one process per tree and round, plan_ms.py of this folder; medians over the rounds).
B=$1; A=$2; R=$3; N=$4; shift 4
HERE=$(cd "$(dirname "$0")" && pwd)
for i in $(seq "$R"); do
  for tree in "$B" "$A"; do
    (cd "$tree" && PYTHONPATH="$tree" /work/main/.venv/bin/python "$HERE/plan_ms.py" "$N" "$@" | sed "s|^|$tree |")
  done
done | /work/main/.venv/bin/python -c "
import json, statistics, sys
d = {}
for line in sys.stdin:
    tree, js = line.split(' ', 1)
    for k, v in json.loads(js).items():
        d.setdefault(k, {}).setdefault(tree, []).append(v)
for k, t in d.items():
    a, b = statistics.median(t['$B']), statistics.median(t['$A'])
    print(f'{k:18s} before {a:7.3f} ms  after {b:7.3f} ms  ratio {b / a:5.3f}')
"

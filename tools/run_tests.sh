#!/usr/bin/env bash
# SPDX-License-Identifier: GPL-3.0-or-later
# The whole suite (make test): the pure tests in plain Python (PD_PURE_PYTHON=1: importing bpy or gpu
# fails), the rest on Blender 5.2 LTS, and the tests marked `compat` on Blender 4.5 LTS.
#
# The 4.5 run goes side by side with the other two: each suite keeps one core busy most of the time
# (the exact references are single-threaded numpy), so on a 2-core machine the two Blenders together
# take about as long as the 5.2 run alone.  Its output is kept in a file and printed once it ends.
# Exit status: non-zero if any of the three failed.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY52=${PY52:-.venv-5.2/bin/python}
PY45=${PY45:-.venv-4.5/bin/python}
PURE_TESTS=(tests/core tests/test_layering.py)

compat_log=$(mktemp -t pd_compat_tests.XXXXXX)
"$PY45" -m pytest -m compat -p no:cacheprovider >"$compat_log" 2>&1 &  # one cache writer: the 5.2 run
compat_pid=$!
# Ctrl-C or a failing shell: the background run goes too, and its log.
trap 'kill "$compat_pid" 2>/dev/null; rm -f "$compat_log"' EXIT

status=0
PD_PURE_PYTHON=1 "$PY52" -m pytest "${PURE_TESTS[@]}" || status=1
"$PY52" -m pytest "${PURE_TESTS[@]/#/--ignore=}" || status=1
wait "$compat_pid" || status=1
echo "==================== Blender 4.5 LTS: the compat tests ===================="
cat "$compat_log"
exit "$status"

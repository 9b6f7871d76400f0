# SPDX-License-Identifier: GPL-3.0-or-later
# Development commands.  Environments are made on first use (tools/setup_env.sh).

PY52 := .venv-5.2/bin/python
PY45 := .venv-4.5/bin/python

.PHONY: env demo docs test lint package bench bench-full bench-stages accuracy

env:
	bash tools/setup_env.sh

# The main job: bake the demo scene and write its comparison report to out/demo (nothing else is written).
demo: env
	$(PY52) tools/blender_cli.py bake --demo --out out/demo

# The README's demo images (tracked in docs/): the same bake, then its sheet and plot copied to docs/.
docs: env
	$(PY52) tools/blender_cli.py bake --demo --out out/docs --docs docs

# The pure tests in plain Python (PD_PURE_PYTHON=1: importing bpy or gpu fails), then the rest of the
# suite on Blender 5.2 LTS; the tests marked `compat` on Blender 4.5 LTS beside them (tools/run_tests.sh).
test: env lint
	PY52=$(PY52) PY45=$(PY45) bash tools/run_tests.sh

# Formatting and lint (ruff, configured in pyproject.toml); make test runs it first.
lint: env
	$(PY52) -m ruff format --check .
	$(PY52) -m ruff check .

# The extension zip, built and validated with Blender's own tool: build/package/.
package: env
	$(PY52) tools/package.py --out build/package

# Benchmark (timings live here, never in tests): quick sweep, or the full one; see bench/README.md.
bench: env
	$(PY52) bench/run.py

bench-full: env
	$(PY52) bench/run.py --full

# Where the time goes against a true floor (one hardware-filtered fetch per pixel); README's stage table.
bench-stages: env
	$(PY52) bench/stages.py --readme --against committed

# Every method's error and fetch count on the canonical scenes; regenerates the README's accuracy table.
accuracy: env
	$(PY52) bench/method_accuracy.py --out bench/results/method_accuracy.json --readme

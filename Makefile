# Two commands do everything on a fresh machine: `make reproduce` and `make test`.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -ec
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# pip's notes about the machine's local indexes are noise; errors still fail the pipe.
QUIET := 2>&1 | { grep -v "is ignored: it is neither a file nor a directory" || true; }

.PHONY: FORCE env browser session reproduce publish paper test lint unit nbval bench lock

env: $(STAMP)

# Which build of the locked torch version (the lock pins torch==2.13.0, no machine path and no
# local version): `local` (default) installs it from pip's configured sources as they are (uv is given
# the same sources: tools/uv_sources.py): on the
# developers' and CI's machines pip's find-links hold the CPU wheel (2.13.0+cpu, which
# ==2.13.0 matches and pip prefers), on a stock machine with only PyPI it is PyPI's build;
# `cpu` takes the CPU build from PyTorch's CPU index; `cuda` takes the same version's CUDA build
# from PyTorch's index for $(CUDA). Everything else comes from the lock in every case. The stamp
# records the build, so switching reinstalls.
TORCH ?= local
CUDA ?= cu130
TORCH_INDEX_cpu := https://download.pytorch.org/whl/cpu
TORCH_INDEX_cuda := https://download.pytorch.org/whl/$(CUDA)
TORCH_VERSION := $(shell sed -n 's/^torch==\([0-9.]*\).*/\1/p' environment.lock)
BUILD := $(VENV)/.torch-build
UV := $(VENV)/bin/uv

# (Re)create the environment when it is missing, a lock or pyproject.toml changed, or TORCH changed.
$(STAMP): environment.lock environment-excludes.txt environment-nodeps.lock pyproject.toml $(if $(filter-out $(shell cat $(BUILD) 2>/dev/null),$(TORCH)),FORCE)
	@case "$(TORCH)" in local|cpu|cuda) ;; *) echo "make env: TORCH=$(TORCH) is not a build; use TORCH=local, cpu or cuda"; exit 2;; esac
	@test -x $(PY) || python3 -m venv $(VENV)
	@test -x $(UV) || $(PY) -m pip install -q uv==0.13.15 $(QUIET)  # uv installs the lock in seconds where pip takes minutes
ifeq ($(TORCH),local)
	$(UV) pip install --python $(PY) -q --compile-bytecode $$($(PY) tools/uv_sources.py) --excludes environment-excludes.txt -r environment.lock
else
	grep -v '^torch==' environment.lock > $(VENV)/lock-without-torch.txt
	$(UV) pip install --python $(PY) -q torch==$(TORCH_VERSION)$(if $(filter cpu,$(TORCH)),+cpu) --index-url $(TORCH_INDEX_$(TORCH))
	$(UV) pip install --python $(PY) -q --compile-bytecode $$($(PY) tools/uv_sources.py) --excludes environment-excludes.txt -r $(VENV)/lock-without-torch.txt
endif
	$(PY) -m pip install -q --no-deps --require-hashes -r environment-nodeps.lock $(QUIET)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e . $(QUIET)
	@echo $(TORCH) > $(BUILD)
	@touch $(STAMP)

FORCE:

# The other readings of the split, the seed studies and the robustness study first: notebook 06 of the
# default run reads them. Then the scaling study's CSV and figure (from its data, or its committed CSV), and
# notebook 10, which reads the committed studies.
reproduce: $(STAMP)
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/ablation_pairs.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/split_examples.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/seeds_s1.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/seeds_s2.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/robustness_boltzmann.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/default.yaml
	MPLBACKEND=agg $(PY) -m prefstudy scaling
	MPLBACKEND=agg $(PY) -m prefstudy report

publish: $(STAMP)
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/ablation_pairs.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/split_examples.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/seeds_s1.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/seeds_s2.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/robustness_boltzmann.yaml --to 05
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/default.yaml --publish
	MPLBACKEND=agg $(PY) -m prefstudy scaling
	MPLBACKEND=agg $(PY) -m prefstudy report --publish
	# the README's screenshots: Table I in JupyterLab, and the participants' page on the smoke run
	PREFSTUDY_SCREENSHOTS=runs/publish-screenshots MPLBACKEND=agg $(PY) -m pytest -q -p no:cacheprovider \
		"tests/test_browser.py::test_every_committed_notebook_reads_whole[06_results_table]" \
		tests/test_query_session.py::test_a_participant_answers_ten_queries
	cp runs/publish-screenshots/{notebook06_table1,query_session,query_session_final}.png figures/default/

# A query session for a person (notebook 09 served by Voila): reads the default run's artifacts.
SESSION_PORT ?= 8866
# SESSION_STRATEGY=learned_information_gain: the page chooses each query on the learned posterior (notebook 07's)
SESSION_STRATEGY ?=
# Kernels Voilà starts ahead, each waiting for its visitor with its imports done (0: none); about 250 MB each
SESSION_POOL ?= 2
# Seconds after a visitor takes a started kernel before its replacement starts; a replacement's start
# slows the visitors of that moment: for a wave of participants, SESSION_POOL=20 SESSION_REFILL_S=600
SESSION_REFILL_S ?= 1
session: $(STAMP)
	@test -f data/default/03_simulated_users/costs.npz || { echo "make session: run make reproduce first: the session reads the default run's artifacts"; exit 2; }
	@echo "answers go to data/default/sessions/; ?experimenter=1 adds the experimenter's view"
	@$(PY) -m prefstudy sessions serve --config configs/default.yaml --port $(SESSION_PORT) --pool $(SESSION_POOL) --refill-s $(SESSION_REFILL_S) \
		--out runs/session/09_query_session.ipynb $(if $(SESSION_STRATEGY),--strategy $(SESSION_STRATEGY))

paper: $(STAMP)
	MPLBACKEND=agg $(PY) -m prefstudy run --config configs/paper.yaml

lint: $(STAMP)
	$(VENV)/bin/ruff check prefstudy tests benchmarks notebooks

# On both cores (pytest-xdist; the workers share one smoke chain, tests/conftest.py::smoke_chain),
# each test sent to whichever worker is free
unit: $(STAMP)
	MPLBACKEND=agg $(PY) -m pytest tests -q -n 2 --dist worksteal

# nbval re-executes the committed notebooks on a data folder of its own and draws into runs/: never
# over the user's reproduced data/ or the committed figures (make reproduce stays fresh after it).
NBVAL_DATA := $(CURDIR)/runs/nbval-data
nbval: $(STAMP)
	@test -d $(NBVAL_DATA)/planner_cache || { mkdir -p $(NBVAL_DATA) && cp -r tests/fixtures/planner_cache $(NBVAL_DATA)/planner_cache; }  # SymK's results for these problems (verified when read)
	PREFSTUDY_DATA=$(NBVAL_DATA) PREFSTUDY_FIGURES=$(CURDIR)/runs/nbval-figures MPLBACKEND=agg $(PY) -m pytest -q -p no:cacheprovider --nbval-lax --nbval-cell-timeout=1800 \
		--nbval-sanitize-with tests/nbval_sanitize.cfg notebooks

# The browser tests drive Debian's Chromium with Playwright (no browser download): install it when missing.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
browser:
	@command -v chromium >/dev/null || { echo "chromium is missing: installing Debian's chromium for the browser tests (apt-get)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium >/dev/null; }

# nbval runs beside the unit tests (their files are apart: nbval's in runs/nbval-*, the unit
# tests' in temporary folders), each one's output printed whole when it ends.
test: browser lint
	@$(MAKE) --no-print-directory -j2 --output-sync=target unit nbval

bench: $(STAMP)
	$(PY) benchmarks/bench_planning.py configs/default.yaml
	$(PY) benchmarks/bench_dataset.py
	$(PY) benchmarks/bench_targets.py
	$(PY) benchmarks/bench_training.py
	$(PY) benchmarks/bench_active.py
	$(PY) benchmarks/bench_session.py
	$(PY) benchmarks/bench_server.py

# Regenerate environment.lock from requirements.in (with the uv that make env installs).
lock:
	$(UV) pip compile requirements.in --excludes environment-excludes.txt --python-version 3.11 --no-header -o environment.lock

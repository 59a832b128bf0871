# Two commands do all set-up on a fresh machine (see README.md):
#   make reproduce   - create .venv, install, run the main job (the trade-off, smoke-sized)
#   make test        - create .venv, install, run the whole test suite (notebooks and docs too)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= results/quick
# PyPI's torch 2.13.0 for Linux is a CUDA build (several GB); on a machine without a local CPU
# wheel, `make TORCH_INDEX=https://download.pytorch.org/whl/cpu ...` installs the CPU-only one.
TORCH_INDEX ?=
# `make lock` installs with CONSTRAINTS= (nothing pinned) and writes the resolved versions back.
CONSTRAINTS ?= constraints.txt

.PHONY: install lock browser reproduce demo test test-all docs bench bench-peers student-notebooks clean

# constraints.txt pins every package the tests, notebooks and docs build were run with (on Python
# 3.11), so a fresh machine resolves what was tested, not the newest releases of the day.
$(BIN)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==26.3.1
	# The CPU build of torch lies on disk; installing it first, pinned, keeps pip from
	# downloading a CUDA build for the range in pyproject.toml.
	$(BIN)/python -m pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install --quiet $(if $(CONSTRAINTS),-c $(CONSTRAINTS)) -e '.[dev]'
	touch $@

install: $(BIN)/.installed

# Moves every pin to the newest versions pyproject.toml admits; then `make test` and commit.
lock:
	rm -rf $(VENV)
	$(MAKE) install CONSTRAINTS=
	$(BIN)/python scripts/lock.py

# The browser test (tests/test_browser.py) drives Debian's chromium with playwright (from the test
# extra); as root, a missing chromium is installed with apt-get. Elsewhere the test is skipped.
browser:
	@if ! command -v chromium >/dev/null && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		(apt-get update -q && apt-get install -y -q chromium) >/dev/null \
		|| echo "chromium could not be installed: the browser test will be skipped"; fi

# The main job: DropoutDAgger's trade-off on the Dubins room (car at 5 m/s), smoke-sized, 3 seeds.
reproduce: install
	$(BIN)/dropdagger reproduce tradeoff_dubins --quick --out $(OUT) --workers 2
	$(BIN)/dropdagger report $(OUT) --tradeoff --quiet
	@echo "The picture: $(OUT)/figures/tradeoff_dubins.png"

demo: install
	$(BIN)/dropdagger demo --out results/demo

# The tests that touch compiled code run a second time with every compiled part off, so the
# Python and torch twins that machines without a compiler use stay tested.
COMPILED_TESTS := tests/test_dubins_room.py tests/test_batch.py tests/faults/test_batch_slots.py tests/test_dubins_expert.py tests/test_training.py tests/test_compiled.py

test: install browser
	$(BIN)/python -m pytest -n 2 --dist loadfile
	DROPDAGGER_COMPILED=0 $(BIN)/python -m pytest -n 2 --dist loadfile -q -o addopts="" -m "not slow" $(COMPILED_TESTS)
	# Not --quiet: it hides the warnings that --strict counts.
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

test-all: install browser
	$(BIN)/python -m pytest -n 2 --dist loadfile -m "slow or not slow"

docs: install  # the site with the notebooks executed (quick mode) into site/
	NO_MKDOCS_2_WARNING=1 DOCS_EXECUTE=true DROPDAGGER_QUICK=1 $(BIN)/mkdocs build --strict

bench: install
	for f in benchmarks/bench_*.py; do [ $$f = benchmarks/bench_peers.py ] || $(BIN)/python $$f || exit 1; done

# dropdagger beside the imitation library (benchmarks/bench_peers.py), which needs an environment of
# its own (imitation 1.0.1 pins gymnasium 0.29 and stable-baselines3 2.2, with numpy 1.x).
PEERS ?= .venv-peers
$(PEERS)/.installed: benchmarks/peers-requirements.txt
	$(PYTHON) -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install --quiet pip==26.3.1
	$(PEERS)/bin/python -m pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(PEERS)/bin/python -m pip install --quiet -r benchmarks/peers-requirements.txt
	touch $@

bench-peers: install $(PEERS)/.installed
	$(BIN)/python benchmarks/bench_peers.py --peers-python $(PEERS)/bin/python

student-notebooks: install  # the notebooks without their solutions, into results/student-notebooks/
	$(BIN)/python scripts/student_notebooks.py

clean:
	rm -rf $(VENV) $(PEERS) site .pytest_cache

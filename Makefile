# parnav: `make demo` and `make test` work on a fresh machine with Python 3.11 and make.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint fuzz clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# the main job: SITL harness + companion over loopback UDP, demo mission, plot and logs in out/
demo: $(STAMP)
	$(VENV)/bin/parnav demo --out out

# end-to-end tests mostly wait on real time, so four workers share the two cores
test: $(STAMP)
	$(PY) -m pytest -q -n 4

bench: $(STAMP)
	$(PY) benchmarks/guidance_suite.py
	$(PY) benchmarks/companion_loop.py
	$(PY) benchmarks/estimation.py
	$(PY) benchmarks/obstacles.py

# atheris over the MAVLink receive paths (not part of CI): FUZZ_RUNS inputs, 0 crashes
FUZZ_RUNS ?= 1000000
fuzz: $(STAMP)
	$(PY) -m pip install --quiet 'atheris>=2.3,<4'
	mkdir -p fuzz/corpus
	$(PY) fuzz/make_corpus.py fuzz/corpus
	$(PY) fuzz/fuzz_receive.py -atheris_runs=$(FUZZ_RUNS) fuzz/corpus

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache

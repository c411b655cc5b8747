# parnav: `make demo` and `make test` work on a fresh machine with Python 3.11 and make.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench bench-quick bench-report lint docs fuzz clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# the main job: SITL harness + companion over loopback UDP, demo mission, plot and logs in out/
demo: $(STAMP)
	$(VENV)/bin/parnav demo --out out

# lint and types, the documentation site, then every test; end-to-end tests (tests/e2e)
# mostly wait on real time, so four workers share the two cores; tests marked with one
# xdist_group share a worker (the Ray tests: one Ray instance)
test: lint docs
	$(PY) -m pytest -q -n 4 --dist loadgroup

# every benchmarks/bench_*.py is a benchmark (a new one is picked up by itself); the
# other modules there (machine.py, report.py) are helpers. The prefix keeps a benchmark
# from shadowing a package (benchmarks/ is sys.path[0] when one runs)
BENCH_ALL     := $(sort $(wildcard benchmarks/bench_*.py))
# the long ones (fault matrix ~30 min, campaigns), left out by bench-quick
BENCH_SLOW    := benchmarks/bench_faults.py benchmarks/bench_campaign.py
BENCH_QUICK   := $(filter-out $(BENCH_SLOW),$(BENCH_ALL))

# each benchmark writes benchmarks/results/<suite>.json and .md; report.py then writes
# the full report into docs/benchmarks.md and the headline table into README.md, each
# between the bench:begin / bench:end markers (make test fails while either is stale)
bench: $(STAMP)
	@set -e; for b in $(BENCH_ALL); do echo "== $$b"; $(PY) $$b; done
	$(PY) benchmarks/report.py

bench-quick: $(STAMP)
	@set -e; for b in $(BENCH_QUICK); do echo "== $$b"; $(PY) $$b; done
	$(PY) benchmarks/report.py

# only the report (docs/benchmarks.md and the README block), from the results already there
bench-report: $(STAMP)
	$(PY) benchmarks/report.py

# atheris over the MAVLink receive paths (not part of CI): FUZZ_RUNS inputs, 0 crashes
FUZZ_RUNS ?= 1000000
fuzz: $(STAMP)
	$(PY) -m pip install --quiet 'atheris>=2.3,<4'
	mkdir -p fuzz/corpus
	$(PY) fuzz/make_corpus.py fuzz/corpus
	$(PY) fuzz/fuzz_receive.py -atheris_runs=$(FUZZ_RUNS) fuzz/corpus

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the documentation site (docs/, mkdocs.yml) into build/site; a broken link fails it
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir build/site

clean:
	rm -rf $(VENV) out .pytest_cache

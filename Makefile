# hrc-replay: `make demo` and `make test` do all the set-up on a fresh machine.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TORCH  ?= 2.13.0

.PHONY: demo test bench lint docs reports fixtures clean fuzz

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "hrc-replay needs Python 3.11 or newer ($(PYTHON) is older)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first: left to resolve `torch>=2.13` alone, pip takes a CUDA build of GBs
	$(PY) -m pip install --quiet 'torch==$(TORCH)'
	$(PY) -m pip install --quiet -e '.[dev,learn,docs]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/replay demo --out demo-out

# pytest exits 5 when it collected no test: that is a failure here, never a silent pass
test: $(STAMP)
	@$(PY) -m pytest -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests" >&2; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(VENV)/bin/replay bench --out benchmarks/latest.json

# the long fuzz campaign over every reader (replay.testing.fuzz_campaign), in shards: FUZZ_INPUTS mutated
# inputs per reader of seed FUZZ_SEED, FUZZ_JOBS processes at once; each run reads only the inputs
# that no current shard in benchmarks/fuzz_shards/ covers (stopping after FUZZ_MINUTES, if set), so
# runs add up; benchmarks/fuzz_campaign.json is their sum. Each input that crashes a reader is
# recorded under tests/readers/fuzz_regressions/<reader>/, which tests/readers/test_fuzz.py replays
FUZZ_INPUTS  ?= 1000000
FUZZ_SEED    ?= 1
FUZZ_JOBS    ?= $(shell nproc)
FUZZ_TARGETS ?=
FUZZ_MINUTES ?=
fuzz: $(STAMP)
	nice $(PY) -m replay.testing.fuzz_campaign --shards benchmarks/fuzz_shards --fill \
		--inputs $(FUZZ_INPUTS) --seed $(FUZZ_SEED) --jobs $(FUZZ_JOBS) \
		$(if $(FUZZ_TARGETS),--targets $(FUZZ_TARGETS)) $(if $(FUZZ_MINUTES),--minutes $(FUZZ_MINUTES)) \
		--out tests/readers/fuzz_regressions --json benchmarks/fuzz_campaign.json

# ruff, and the layers of pyproject.toml's import-linter contracts (readers know nothing above the
# log, generic code names no study, ...)
lint: $(STAMP)
	$(VENV)/bin/ruff check replay tests examples benchmarks
	$(VENV)/bin/ruff format --check replay tests examples benchmarks
	$(VENV)/bin/lint-imports

# the documentation site (mkdocs.yml) in strict mode, so any warning (a broken link, a name that is
# gone from the code) fails it; offline, into site/. NO_MKDOCS_2_WARNING quiets Material's banner.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

# each study's reference report (reports/<study>/, reports/README.md): several minutes
reports: $(STAMP)
	$(PY) reports/build.py

fixtures: $(STAMP)
	$(PY) -m replay.testing.synthetic fixtures
	$(VENV)/bin/replay synth reaching --out fixtures/reaching --participants 2 --trials 2 --seed 0

clean:
	rm -rf $(VENV) demo-out site .pytest_cache .ruff_cache

# Two commands for users: `make demo` and `make test`. Both set everything up first:
# the system library open3d needs, a virtual environment in .venv, and the package with
# its extras. The set-up is idempotent: the second run only checks and goes straight on.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test docs bench trials ablations setup sysdeps browser constraints clean

demo: setup
	$(PY) -m toolkit

test: setup browser
	TOOLKIT_TEST=1 MPLBACKEND=Agg $(PY) -m pytest

# the documentation site into site/ (docs/ pages and the API reference from the docstrings); strict:
# a warning (a broken link, a docstring that names a parameter the signature lacks) fails it
docs: setup
	$(PY) -m mkdocs build --strict

bench: setup
	$(PY) -m pip install -q -c constraints.txt -e '.[test,bench]'
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# N randomized trials of the whole procedure (seeds 0 .. N-1) on a local Dask cluster (resumes an
# interrupted run, and extends a shorter one, also from the stored table's trials of this same code);
# the stored result in data/trials/ is this run's table, with the failures' pictures
N ?= 100
trials: setup
	$(PY) -m toolkit.trials --n $(N) --out out/trials $(if $(wildcard data/trials/trials.parquet),--resume-from data/trials/trials.parquet)
	@mkdir -p data/trials
	$(PY) -c "from toolkit.trials import load_results; load_results('out/trials').to_parquet('data/trials/trials.parquet', index=False)"
	rm -rf data/trials/pictures && mkdir -p data/trials/pictures && (cp out/trials/pictures/*.png data/trials/pictures/ 2>/dev/null || true)

# every ablation arm (toolkit.trials.ablation.ABLATIONS) on the same seeds 0..N_ABLATION-1, resumable
N_ABLATION ?= 200
ablations: setup
	$(PY) -m toolkit.trials --ablations --n $(N_ABLATION) --out out/ablations
	@mkdir -p data/trials
	cp out/ablations/ablations.parquet data/trials/ablations.parquet

setup: sysdeps $(STAMP)

# open3d imports libusb-1.0 at load time; Debian ships it as libusb-1.0-0. The real-browser test
# (tests/test_browser.py) drives Debian's chromium with playwright; `make test` installs it.
sysdeps:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if command -v apt-get >/dev/null 2>&1; then \
	    echo "Installing libusb-1.0-0 (needed by open3d)"; \
	    SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	    $$SUDO apt-get update -qq && $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else \
	    echo "warning: libusb-1.0 not found and apt-get unavailable; install it for open3d" >&2; \
	  fi; \
	fi

browser:
	@if ! command -v chromium >/dev/null 2>&1; then \
	  if command -v apt-get >/dev/null 2>&1; then \
	    echo "Installing chromium (the real-browser test drives it)"; \
	    SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	    $$SUDO apt-get update -qq && $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else \
	    echo "warning: chromium not found and apt-get unavailable; tests/test_browser.py will fail" >&2; \
	  fi; \
	fi

# the dependencies at the versions in constraints.txt (the ones the figures were measured with)
$(STAMP): pyproject.toml constraints.txt
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	@touch $@

# refresh constraints.txt from what .venv has now (on purpose: re-measure what changed)
constraints: setup
	@{ sed -n '1,2p' constraints.txt; $(PY) -m pip freeze --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) out

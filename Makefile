# The two commands of the README: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= out/demo

.PHONY: demo test install install-dev system-deps clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# Stamp files: reinstall when pyproject.toml or the compiled part's source changes.
COMPILED := objnav_data/recording/packed_handoff.c
$(VENV)/.installed: pyproject.toml $(COMPILED) | $(PY)
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml $(COMPILED) | $(PY)
	$(PY) -m pip install --quiet -e '.[dev,allenact,ray]'
	$(PY) -m pip install --quiet --no-deps allenact==0.5.4 allenact-plugins==0.5.4
	touch $(VENV)/.installed $@

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

demo: install
	$(PY) -m viewers.demo --out $(OUT)

system-deps:
	@bash tests/install_system_deps.sh

test: install-dev system-deps
	RERUN_ANALYTICS=false $(PY) -m pytest -q

clean:
	rm -rf $(VENV) out build *.egg-info objnav_data/recording/packed_handoff.*.so

# curvetrack: `make demo` and `make test` are the whole set-up on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test docs reference clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,docs,outside]'
	touch $(STAMP)

demo: venv
	MPLBACKEND=Agg $(BIN)/curvetrack demo

test: venv
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

# The documentation site into site/, offline; --strict: a broken link or a missing page fails it.
docs: venv
	NO_MKDOCS_2_WARNING=1 MPLBACKEND=Agg $(BIN)/mkdocs build --strict

# The dissertation's runs at full length into runs/reference/, and the results pages' tables
# (Sec. 5.1 in under a minute; Sec. 5.2 with Ipopt, about 15 min).
reference: venv
	MPLBACKEND=Agg $(BIN)/python benchmarks/reference.py --docs

clean:
	rm -rf $(VENV) build site src/*.egg-info .pytest_cache

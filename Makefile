# curvetrack: `make demo` and `make test` are the whole set-up on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test reference reference-cascade clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: venv
	MPLBACKEND=Agg $(BIN)/curvetrack demo

test: venv
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache

# Every Sec. 5.2 scenario at full length into runs/reference, then the README's table (~15 min).
reference: venv
	for f in scenarios/dmpc-*.toml; do MPLBACKEND=Agg $(BIN)/curvetrack run $$f --out runs/reference/$$(basename $$f .toml) || exit 1; done
	$(BIN)/python -m curvetrack.experiments.report runs/reference/*

# The three Sec. 5.1 scenarios, robust and nominal, under both acceleration readings, at full
# length, then their table (under a minute): the README's Sec. 5.1 tables.
reference-cascade: venv
	for f in scenarios/quad-*.toml; do for r in true false; do for a in measured model; do \
	  MPLBACKEND=Agg $(BIN)/curvetrack run $$f --set controller.robust=$$r --set "controller.acceleration=\"$$a\"" \
	    --out runs/reference/$$(basename $$f .toml)-robust-$$r-$$a || exit 1; done; done; done
	$(BIN)/python -m curvetrack.experiments.report runs/reference/quad-*

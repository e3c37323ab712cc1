PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[viz,test,cluster]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/formation run paper_switching --out runs/paper
	$(BIN)/formation plot runs/paper
	$(BIN)/formation verify runs/paper

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP) lint
	$(BIN)/pytest

clean:
	rm -rf $(VENV) runs .pytest_cache

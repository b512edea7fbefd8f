# The two commands of the README: `make demo` and `make test`. Each does its own
# set-up (system libraries, .venv, the package, the default assets) and skips what
# is already done.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.physrig-installed

.PHONY: demo test setup assets clean-venv

demo: setup
	$(BIN)/physrig preview -o out/demo.mp4

test: setup
	$(BIN)/python -m pytest

setup: $(STAMP)
	@PYTHON=$(PYTHON) bash scripts/system-deps.sh
	@$(BIN)/physrig assets

# Reinstalled only when the project's metadata changes.
$(STAMP): pyproject.toml
	@PYTHON=$(PYTHON) bash scripts/system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test]'
	@touch $@

clean-venv:
	rm -rf $(VENV)

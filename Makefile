# The two commands of the README: `make demo` and `make test`. Each does its own
# set-up (system libraries, .venv, the package, the default assets) and skips what
# is already done.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.physrig-installed

.PHONY: demo test setup assets clean-venv

# The mission in one command: a synthetic performance (physrig renders a face with exact
# ground truth), then video in, physically based animated character out: tracked,
# fitted, cloned onto a second character (MediaPipe's canonical face), simulated, side by
# side in out/demo.mp4, with the animation as GLB and Live Link Face CSV.
demo: setup
	$(BIN)/physrig synth -o out/demo_performance --seconds 6 --neutral-seconds 1 --random-state 7
	$(BIN)/physrig animate out/demo_performance/video.mp4 --character canonical-face -o out/demo.mp4 \
		--glb out/demo.glb --csv out/demo.csv

test: setup
	$(BIN)/python -m pytest

# The project's own bytecode, compiled here: an editable install compiles none, and where
# PYTHONDONTWRITEBYTECODE is set Python would compile every module at every command's start.
setup: $(STAMP)
	@PYTHON=$(PYTHON) bash scripts/system-deps.sh
	@$(BIN)/python -m compileall -q physrig tracking rig render export pipeline > /dev/null
	@$(BIN)/physrig assets

# Reinstalled only when the project's metadata changes.
$(STAMP): pyproject.toml
	@PYTHON=$(PYTHON) bash scripts/system-deps.sh
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test]'
	@touch $@

clean-venv:
	rm -rf $(VENV)

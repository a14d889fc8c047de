# The two commands of the README: `make demo` and `make test`. Both run `make setup` first.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PACKAGES := twip_msgs_py twip_control twip_sim twip_drivers twip_bringup
# DDS discovery stays on this machine unless the caller opts in (docs/deployment.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND ?= Agg
# One BLAS thread: the threads of a bigger pool only spin after each call (docs/running.md).
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: setup install demo test bench clean
setup: $(VENV)/.deps-installed install
	@tools/make_venv.sh --check $(VENV)

$(VENV)/.deps-installed: requirements.txt
	@# the distribution's optimized python3 when it matches the one on PATH (tools/make_venv.sh)
	@test -x $(PY) || tools/make_venv.sh $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $@

# Regular (non-editable) install: editable installs carry no data files, so `ros2 run` and
# the ament index would not see the packages (docs/running.md). Only when a source, config or
# launch file changed: a forced reinstall on every make also replaced the packages under
# running processes.
SOURCES := $(shell find $(PACKAGES) config tools -type f \( -name '*.py' -o -name '*.yaml' \
	-o -name '*.cfg' -o -name 'package.xml' -o -path '*/resource/*' \) -not -path '*/build/*' \
	-not -path '*/__pycache__/*' -not -path '*.egg-info/*' 2>/dev/null)
# "Changed" is judged by content, not timestamps: the stamp file holds every source's name and
# SHA-256 and is rewritten only when one of them differs, so an edit, a rename, a deletion and
# a file copied in with an old timestamp (`cp -p`, a checkout) all reinstall; a bare touch does not.
SOURCE_LIST := $(VENV)/.sources
$(shell mkdir -p $(VENV) && sha256sum /dev/null $(SOURCES) | sort -k 2 > $(SOURCE_LIST).new && \
	(cmp -s $(SOURCE_LIST).new $(SOURCE_LIST) || mv $(SOURCE_LIST).new $(SOURCE_LIST)); \
	rm -f $(SOURCE_LIST).new)
install: $(VENV)/.pkgs-installed

$(VENV)/.pkgs-installed: $(VENV)/.deps-installed $(SOURCE_LIST)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --force-reinstall $(addprefix ./,$(PACKAGES))
	@# numba compiles plant_sim's kernel in a new venv or after _kernel.py changed (1-3 s) and
	@# caches it (keyed by the source's content): do it here, not as a silent pause in the first
	@# `make demo` (run from /, so that the installed copy is compiled)
	@cd / && $(abspath $(PY)) -m twip_sim._kernel
	@touch $@

# The full node graph (every node its own process) with the simulated plant, in lockstep,
# recorded to an MCAP bag; ends with the Table-2-style summary and the paths of bag and plots.
DEMO_DIR ?= runs/demo-$(shell date +%Y%m%d-%H%M%S)
demo: setup
	$(VENV)/bin/twip launch --scenario walk_assist --mode lockstep --record $(DEMO_DIR)

test: setup
	$(PY) -m pytest

bench: setup
	$(VENV)/bin/twip bench

clean:
	rm -rf $(VENV) build */build */*.egg-info

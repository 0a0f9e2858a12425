# hpd_rearrange: set-up, tests and training. Every target does the set-up it needs, and repeating
# a target only redoes what changed (stamp files inside $(VENV)).
#
#   make setup   virtualenv + package + CPU Vulkan driver + render smoke check
#   make test    set-up, then the test suite, one worker per CPU (PYTEST_ARGS="-k foo -x", TEST_WORKERS=0)
#   make train   set-up, then the default training run (TRAIN_ARGS="--config ssd_easy" for others)
#   make lint    ruff on hpd_rearrange and tests
#   make clean   stamps and caches (never runs/)

PYTHON ?= python3
VENV ?= .venv
PYTEST_ARGS ?=
# pytest-xdist workers for `make test`: one per CPU (`auto`); TEST_WORKERS=0 runs it in one process.
TEST_WORKERS ?= auto
TRAIN_ARGS ?=

PY := $(VENV)/bin/python
# Exit code of `python -m hpd_rearrange.render_check` when this machine cannot render.
NO_RENDER := 3

.PHONY: setup test train lint clean

# setup: everything a fresh machine needs, ending with the render smoke check. A machine that cannot
# render still passes `make setup` (state-mode envs and most tests work; render tests skip), but the
# check's explanation is printed; any other failure of the check fails the target.
setup: $(VENV)/.installed $(VENV)/.vulkan-checked
	@$(PY) -m hpd_rearrange.render_check; rc=$$?; \
	if [ $$rc -eq $(NO_RENDER) ]; then echo "make setup: continuing WITHOUT rendering (see above)"; \
	elif [ $$rc -ne 0 ]; then exit $$rc; fi

# The virtualenv itself, created once.
$(PY):
	$(PYTHON) -m venv $(VENV)

# The package (editable) with its dev tools; reinstalled only when pyproject.toml changes.
$(VENV)/.installed: pyproject.toml | $(PY)
	@echo "installing the package and its dependencies into $(VENV) (a few minutes the first time)"
	$(PY) -m pip install -q --progress-bar off -e '.[dev]'
	@touch $@

# The CPU Vulkan driver (Mesa lavapipe >= 24.3, see the script); run once, or again if the script changes.
$(VENV)/.vulkan-checked: scripts/ensure_cpu_vulkan.sh | $(PY)
	bash scripts/ensure_cpu_vulkan.sh
	@touch $@

# test: the whole suite (tests/, from pyproject.toml), over $(TEST_WORKERS) workers; worksteal because a
# few tests take minutes and most take a second.
test: setup
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal $(PYTEST_ARGS)

# train: the trainer's embedded default (a CPU-sized SSD run in state mode); TRAIN_ARGS passes options.
train: setup
	$(PY) -m hpd_rearrange.train $(TRAIN_ARGS)

# lint: ruff (installed by the dev extra) on the package and the tests.
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check hpd_rearrange tests

# clean: the set-up stamps (the next `make setup` reinstalls and rechecks) and caches; keeps $(VENV)
# itself and runs/.
clean:
	rm -f $(VENV)/.installed $(VENV)/.vulkan-checked
	rm -rf .pytest_cache .ruff_cache build *.egg-info
	find . -path ./$(VENV) -prune -o -path ./runs -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

# Two commands do everything on a fresh machine:
#   make demo   set up (once), then run the main job on the embedded MuJoCo world
#   make test   set up (once), then lint and run the tests
# Set-up finds Python 3.12 itself (VING_PYTHON, python3.12 on PATH, pyenv, ~/.pyenv, uv),
# builds one virtual environment in .venv and reuses it until pyproject.toml changes.

VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.ving-installed
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1

.PHONY: demo test setup lint clean-venv pretrained

demo: $(STAMP)
	$(VENV)/bin/ving demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m pytest

setup: $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

$(STAMP): pyproject.toml
	@py="$$(./.ci/find-python)" || exit 2; \
	if [ ! -x "$(PY)" ] || ! "$(PY)" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then \
		echo "ving: creating $(VENV) with $$py"; rm -rf "$(VENV)"; "$$py" -m venv "$(VENV)" || exit 2; \
	fi; \
	"$(PY)" -m pip install --quiet --upgrade pip && \
	"$(PY)" -m pip install --quiet -e '.[test]' && touch "$(STAMP)"

# The shipped source model (models/pretrained/urban): 20 minutes of robot time in each of
# eight urban towns (teleop and random walks); 4000 training steps on the first four, then
# 3000 more on all eight (~70 min on 2 cores in all; README: "A source model of eight towns").
SOURCE := build/urban-source
pretrained: $(STAMP)
	rm -rf $(SOURCE) build/urban-4
	for s in 0 1 2 3; do \
		$(VENV)/bin/ving collect --site $(SOURCE) --place urban --seed $$s --driver teleop --minutes 14 --quiet && \
		$(VENV)/bin/ving collect --site $(SOURCE) --place urban --seed $$s --driver random --minutes 6 --quiet || exit 1; \
	done
	$(VENV)/bin/ving train --site $(SOURCE) --steps 4000 --export build/urban-4
	for s in 4 5 6 7; do \
		$(VENV)/bin/ving collect --site $(SOURCE) --place urban --seed $$s --driver teleop --minutes 14 --quiet && \
		$(VENV)/bin/ving collect --site $(SOURCE) --place urban --seed $$s --driver random --minutes 6 --quiet || exit 1; \
	done
	$(VENV)/bin/ving train --site $(SOURCE) --from build/urban-4 --steps 3000 --export models/pretrained/urban

clean-venv:
	rm -rf $(VENV)

# finsim: two commands on a fresh machine.
#   make demo   set up .venv and run the main job on the built-in defaults
#   make test   set up .venv and run the test suite
PY ?= python3
VENV := .venv
PIP := $(VENV)/bin/pip
FINSIM := $(VENV)/bin/finsim
EXTRAS ?= all
OUT ?= results
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: setup demo test tank clean

$(VENV)/.installed: pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints.txt -e ".[$(EXTRAS)]"
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(FINSIM) reproduce --out $(OUT)

tank: setup
	$(FINSIM) tank

test: setup
	$(VENV)/bin/python -m pytest -q

clean:
	rm -rf $(VENV) results .pytest_cache

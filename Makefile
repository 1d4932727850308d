# The two commands of the README: `make report` (the main job) and `make test`.
# `make test UNLOCKED=1` runs against the newest versions pyproject.toml allows instead of the lock.
VENV     := .venv
STAMP    := $(VENV)/.demval-installed
DEMVAL   := $(VENV)/bin/demval
UNLOCKED ?=

.PHONY: setup test report baseline lock clean

$(STAMP): pyproject.toml requirements.lock scripts/setup.sh
	bash scripts/setup.sh
	touch $@

ifeq ($(UNLOCKED),1)
# reinstalled every time, and the locked stamp dropped so that the next plain make goes back to the lock
setup:
	DEMVAL_UNLOCKED=1 bash scripts/setup.sh
	rm -f $(STAMP)
else
setup: $(STAMP)
endif

# the tools first (yade, headless Chromium: missing ones fail unless DEMVAL_NO_YADE=1 /
# DEMVAL_NO_BROWSER=1), the regression check (its drift table), then the suite, whose summary closes the run
test: setup
	$(VENV)/bin/python tests/engines.py
	$(DEMVAL) check --subset fast --quiet
	$(VENV)/bin/python -m pytest -q -p no:cacheprovider

# every bundled case on both engines, with the throughput page (refdem beside yade -j1) linked in
report: setup
	$(DEMVAL) bench --sizes 1000,4000 --steps 200 --out reports/latest --quiet
	$(DEMVAL) report --out reports/latest

baseline: setup
	$(DEMVAL) baseline update --subset ci

# requirements.lock: exact, hash-checked versions of every dependency for Python >= 3.11 on any
# platform, resolved from pyproject.toml's ranges with uv (one version per package where one fits all)
lock: setup
	$(VENV)/bin/python -m pip install -q uv
	$(VENV)/bin/uv pip compile pyproject.toml --extra test --universal --fork-strategy fewest \
	  --python-version 3.11 --generate-hashes --upgrade -o requirements.lock

clean:
	rm -rf $(VENV) out reports/latest

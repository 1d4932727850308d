# The two commands of the README: `make report` (the main job) and `make test`.
VENV   := .venv
STAMP  := $(VENV)/.demval-installed
DEMVAL := $(VENV)/bin/demval

.PHONY: setup test report baseline clean

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $@

setup: $(STAMP)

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

clean:
	rm -rf $(VENV) out reports/latest

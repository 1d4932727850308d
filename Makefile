# The two commands of the README: `make report` (the main job) and `make test`.
VENV   := .venv
STAMP  := $(VENV)/.demval-installed
DEMVAL := $(VENV)/bin/demval

.PHONY: setup test report clean

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $@

setup: $(STAMP)

test: setup
	$(VENV)/bin/python -m pytest -q -p no:cacheprovider

report: setup
	$(DEMVAL) report --out reports/latest

clean:
	rm -rf $(VENV) out reports/latest

#!/usr/bin/env bash
# Idempotent set-up of a fresh Debian machine: system packages (yade, python3-venv), then .venv
# with the exact versions of requirements.lock (the ones CI tested). DEMVAL_UNLOCKED=1 installs
# the newest versions pyproject.toml allows instead (`make test UNLOCKED=1`).
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else return 1; fi; }

apt_install() {
  export DEBIAN_FRONTEND=noninteractive
  if [ ! -f /tmp/.demval-apt-updated ]; then as_root apt-get update -qq && touch /tmp/.demval-apt-updated; fi
  as_root apt-get install -y -qq "$@"
}

PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c "import venv, ensurepip" >/dev/null 2>&1; then
  echo "setup: installing python3-venv" >&2
  apt_install python3-venv python3-pip || { echo "setup: cannot install python3-venv (need root or sudo)" >&2; exit 2; }
fi

if ! command -v yade >/dev/null 2>&1; then
  echo "setup: installing yade (Debian package)" >&2
  apt_install yade || echo "setup: WARNING: could not install yade; tests that need it will be skipped" >&2
fi

# headless Chromium for the browser test of the report (tests/test_html_report.py skips without it)
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
  echo "setup: installing chromium and chromium-driver" >&2
  apt_install chromium chromium-driver || echo "setup: WARNING: could not install chromium; the browser test will be skipped" >&2
fi

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
if [ "${DEMVAL_UNLOCKED:-0}" = 1 ]; then
  echo "setup: UNLOCKED: the newest versions pyproject.toml allows, not requirements.lock" >&2
  .venv/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e ".[test]"
else
  # hash-checked exact versions, then the project itself without touching them
  .venv/bin/python -m pip install -q --require-hashes -r requirements.lock
  .venv/bin/python -m pip install -q --no-deps -e .
fi
echo "setup: ok ($(.venv/bin/python --version), yade: $(command -v yade || echo missing))"

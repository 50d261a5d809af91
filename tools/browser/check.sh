#!/usr/bin/env bash
# Real-browser widget check (see widget_check.js). Run from the repository root after `make test`.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
work="$(mktemp -d)"
"$root/.venv/bin/python" - "$work" <<'PY'
import sys, nbformat
nb = nbformat.v4.new_notebook()
nb.cells = [nbformat.v4.new_code_cell(
    '%matplotlib inline\nfrom cbf_lab import load_scenario, load_params, widgets\n'
    'sc = load_scenario("single_integrator")\n'
    'widgets.scenario_panel(sc, load_params("paper", sc.dynamics), title="S1 explorer")')]
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nbformat.write(nb, f"{sys.argv[1]}/panel.ipynb")
PY
root_flag=""; [ "$(id -u)" = 0 ] && root_flag="--allow-root"
"$root/.venv/bin/jupyter" lab --no-browser $root_flag --port 8899 --IdentityProvider.token=tok123 \
    --ServerApp.root_dir="$work" > "$work/lab.log" 2>&1 &
lab=$!
trap 'kill $lab 2>/dev/null; rm -rf "$work"' EXIT
sleep 6
node "$here/widget_check.js"

#!/usr/bin/env bash
# Rewrite constraints.txt from the active environment (the project itself left out), so that
# `pip install -e ".[dev]" -c constraints.txt` reproduces it. Run inside the environment you measured in.
set -euo pipefail
cd "$(dirname "$0")/.."
{
  echo "# The set every figure in README.md and docs/ was measured on (pip freeze of the CI environment)."
  echo "# Installed with: pip install -e \".[dev]\" -c constraints.txt  (README, Set up). Regenerate with"
  echo "# scripts/freeze_constraints.sh after an upgrade, and re-measure what depends on it (docs/results.md)."
  pip freeze | grep -v '^-e \|^unilm-nav\|^unilm_nav' | sort -f
} > constraints.txt
echo "wrote constraints.txt ($(grep -vc '^#' constraints.txt) pins)"

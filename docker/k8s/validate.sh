#!/usr/bin/env bash
# Validates docker/k8s/*.yaml against the Kubernetes API schemas, offline: kubernetes-validate (PyPI)
# carries the schemas of every Kubernetes release in the package. Strict: unknown fields are errors, as
# a typo in a manifest would silently be ignored by kubectl otherwise. A deliberately broken copy must
# fail, so that the check cannot pass by validating nothing. Run by .ci/run.
set -euo pipefail
cd "$(dirname "$0")"
python3 -m pip install --quiet --disable-pip-version-check kubernetes-validate==1.37.0
kubernetes-validate --strict --kubernetes-version 1.33.0 coordinator.yaml worker.yaml
broken="$(mktemp --suffix=.yaml)"
trap 'rm -f "$broken"' EXIT
sed 's/terminationGracePeriodSeconds:/terminationGracePeriodSecond:/' worker.yaml > "$broken"
if kubernetes-validate --strict --quiet --kubernetes-version 1.33.0 "$broken" > /dev/null 2>&1; then
    echo "validate.sh: a manifest with a misspelled field passed: the validator is not checking" >&2
    exit 1
fi
echo "docker/k8s: manifests valid against Kubernetes 1.33 (strict)"

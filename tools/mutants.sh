#!/usr/bin/env bash
# Mutation testing, on demand (issue #14): `make mutants` or tools/mutants.sh [MODULE ...]
#
# cosmic-ray mutates one module at a time (an operator flipped, a comparison changed, a
# constant moved, a condition negated...) and runs the tests that cover that module after
# each mutation; a mutant that no test fails "survived": a change of behaviour the tests
# would not notice. The survivors are printed with their diffs, module by module.
#
# It works on a scratch copy of the work tree (MUTANTS_DIR/tree): the tree itself is never
# touched. cosmic-ray lives in its own venv (MUTANTS_DIR/venv, installed on first use,
# version pinned below: it is not a dependency of eva_ros); the tests run in .venv.
#
# Slow: one test run per mutant (sync.py: ~300 mutants, ~20 min on 2 cores). Bound it:
#   MODULES       default: every module of eva_ros/stream and eva_ros/runtime (hours)
#   BUDGET_S      wall seconds per module (default 1800); past it the rest is reported as
#                 not run
#   JOB_TIMEOUT   seconds per mutant's test run (default 120: a mutant that hangs is killed)
# A module's tests are test/<stage>/test_<module>*.py plus the few listed in tests_for; a
# module without any is skipped, saying so. Node tests (test/nodes, real DDS) are not run.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
out=${MUTANTS_DIR:-$root/build/mutants}
budget=${BUDGET_S:-1800}
job_timeout=${JOB_TIMEOUT:-120}
COSMIC_RAY=cosmic-ray==8.7.0
COUNT='
import json, sys
n = {"killed": 0, "survived": 0, "filtered": 0, "not run": 0}
for line in sys.stdin:
    job, result = json.loads(line)
    if result is None:
        n["not run"] += 1
    elif result["worker_outcome"] == "skipped":
        n["filtered"] += 1
    else:
        n["killed" if result["test_outcome"] != "survived" else "survived"] += 1
print(", ".join(f"{v} {k}" for k, v in n.items()))
'

tests_for() {  # the test files of one module (relative paths), space-separated
    local module=$1 stem stage extra=''
    stem=$(basename "$module" .py)
    stage=$(basename "$(dirname "$module")")
    case "$module" in
        */stream/sync.py) extra='test_pipeline_restart.py test_input.py test_pairing.py' ;;
        */stream/input.py) extra='test_pipeline_restart.py test_sync_clock.py' ;;
        */stream/windows.py) extra='test_input.py test_pipeline_restart.py' ;;
        */stream/evt3.py|*/stream/cdr.py|*/stream/image.py) extra='test_properties.py' ;;
        */stream/decode.py) extra='test_input.py test_input_counts.py' ;;
        */runtime/diagnostics.py) extra='test_engine.py' ;;
    esac
    local files=() f
    for f in test/"$stage"/test_"$stem".py test/"$stage"/test_"$stem"_*.py; do
        [ -f "$f" ] && files+=("$f")
    done
    for f in $extra; do
        [ -f "test/$stage/$f" ] && files+=("test/$stage/$f")
    done
    echo "${files[@]:-}"
}

if [ $# -gt 0 ]; then
    modules=("$@")
elif [ -n "${MODULES:-}" ]; then
    read -r -a modules <<< "$MODULES"
else
    modules=(eva_ros/stream/*.py eva_ros/runtime/*.py)
fi

if [ ! -x "$out/venv/bin/cosmic-ray" ]; then
    echo "mutants: installing $COSMIC_RAY into $out/venv"
    python3 -m venv "$out/venv"
    "$out/venv/bin/pip" install -q "$COSMIC_RAY"
fi
cr=$out/venv/bin

tree=$out/tree
rm -rf "$tree"
mkdir -p "$tree"
git ls-files -co --exclude-standard -z \
    | while IFS= read -r -d '' f; do [ -e "$f" ] && printf '%s\0' "$f"; done \
    | tar --null -T - -cf - | tar -xf - -C "$tree"
py=$root/.venv/bin/python  # run from the copy: its eva_ros comes first on sys.path

summary=()
for module in "${modules[@]}"; do
    case "$module" in */__init__.py) continue ;; esac
    read -r -a tests <<< "$(tests_for "$module")"
    name=$(echo "$module" | tr '/' '_')
    if [ ${#tests[@]} -eq 0 ]; then
        summary+=("$module: no tests of its own, skipped")
        continue
    fi
    cmd="$py -m pytest -x -q -p no:cacheprovider -p no:randomly ${tests[*]}"
    echo "== $module: ${tests[*]}"
    if ! (cd "$tree" && $cmd > "$out/$name.baseline.log" 2>&1); then
        summary+=("$module: its tests fail unmutated ($out/$name.baseline.log), skipped")
        continue
    fi
    cat > "$out/$name.toml" <<EOF
[cosmic-ray]
module-path = "$tree/$module"
timeout = $job_timeout
excluded-modules = []
test-command = "$cmd"

[cosmic-ray.distributor]
name = "local"

[cosmic-ray.filters.operators-filter]
# binary operators: swapped within + - * / only (the bit and power ones are noise here)
exclude-operators = [
  "core/ReplaceBinaryOperator_.*_(Pow|RShift|LShift|BitOr|BitAnd|BitXor|Mod|FloorDiv)$",
  "core/ReplaceBinaryOperator_(Pow|RShift|LShift|BitOr|BitAnd|BitXor|Mod)_.*",
]
EOF
    session=$out/$name.sqlite
    rm -f "$session"
    "$cr/cosmic-ray" init "$out/$name.toml" "$session" > /dev/null
    "$cr/cr-filter-operators" "$session" "$out/$name.toml"
    (cd "$tree" && timeout "$budget" "$cr/cosmic-ray" exec "$out/$name.toml" "$session") \
        || echo "mutants: $module: stopped after ${budget} s (BUDGET_S)"
    cp "$module" "$tree/$module"  # a stopped run may leave its last mutant in place
    "$cr/cr-report" --show-diff --surviving-only "$session" > "$out/$name.survivors.txt"
    cat "$out/$name.survivors.txt"
    summary+=("$module: $("$cr/cosmic-ray" dump "$session" | "$cr/python" -c "$COUNT")")
done
echo "== mutants: summary (survivors with their diffs: $out/*.survivors.txt)"
printf '%s\n' "${summary[@]}"

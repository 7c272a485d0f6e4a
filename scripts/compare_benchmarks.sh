#!/bin/bash
# Run the same g1talk benchmarks on two checkouts, back to back per benchmark, so that both
# sides meet the same machine load. Each side runs from its own source tree (PYTHONPATH).
#
# Usage: scripts/compare_benchmarks.sh BEFORE_TREE AFTER_TREE OUT_DIR [BENCH ...]
#   default benches: retrieval rvq sync "tracker --workers 2" turn
# Writes OUT_DIR/{before,after}.NAME.out (the JSON is the last line) and .err (stderr and
# /usr/bin/time -v: peak memory, CPU time).
set -euo pipefail
before=$(realpath "$1"); after=$(realpath "$2"); out=$(realpath -m "$3"); shift 3
mkdir -p "$out"
benches=("$@")
[ ${#benches[@]} -eq 0 ] && benches=(retrieval rvq sync "tracker --workers 2" turn)
for b in "${benches[@]}"; do
  name=${b%% *}
  for side in before after; do
    tree=$before; [ $side = after ] && tree=$after
    # shellcheck disable=SC2086
    (cd "$tree" && PYTHONPATH="$tree" /usr/bin/time -v python -m agent.cli bench $b --json \
      > "$out/$side.$name.out" 2> "$out/$side.$name.err")
    echo "$side $name: $(tail -c 200 "$out/$side.$name.out")"
  done
done

#!/usr/bin/env bash
# Build cost of the `foxglove` feature (MCAP logs and the live Foxglove server, docs/logs.md): cold
# release builds of the ground daemon with and without it, alternated ROUNDS times in fresh target
# directories, then the stripped binary sizes. Prints one line per build and the medians and ratio.
#   docs/build-cost.sh [ROUNDS]      (default 2; each round is two cold builds of `ground`)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-2}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
declare -a with without
for r in $(seq "$rounds"); do
    for variant in with without; do
        flags=()
        [ "$variant" = without ] && flags=(--no-default-features)
        dir="$tmp/$variant-$r"
        start=$(date +%s.%N)
        CARGO_TARGET_DIR="$dir" cargo build --release --quiet -p ground "${flags[@]}"
        secs=$(echo "$(date +%s.%N) - $start" | bc)
        strip -o "$dir/ground.stripped" "$dir/release/ground"
        size=$(stat -c %s "$dir/ground.stripped")
        echo "round $r $variant: ${secs} s, stripped binary ${size} B"
        if [ "$variant" = with ]; then with+=("$secs $size"); else without+=("$secs $size"); fi
        rm -rf "$dir/release/build" "$dir/release/deps" "$dir/release/incremental"
    done
done
median() { sort -n | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
wt=$(printf '%s\n' "${with[@]}" | awk '{print $1}' | median)
wot=$(printf '%s\n' "${without[@]}" | awk '{print $1}' | median)
ws=$(printf '%s\n' "${with[@]}" | awk '{print $2}' | median)
wos=$(printf '%s\n' "${without[@]}" | awk '{print $2}' | median)
echo "median build: with foxglove ${wt} s, without ${wot} s, ratio $(echo "scale=2; $wt / $wot" | bc)"
echo "median stripped size: with ${ws} B, without ${wos} B, ratio $(echo "scale=2; $ws / $wos" | bc)"

#!/bin/sh
# Batch replay at scale, measured (not a test: the numbers depend on the machine).
#
#   tests/scripts/replay_scale.sh [KNEEBENCH] [WORKDIR]
#
# 1. Speed: four simulated captures (151 frames each) replayed one after another as
#    single replays, then as one batch on 2 workers; the batch's files must equal the
#    single replays' byte for byte; prints both wall times and their ratio.
# 2. Memory: peak RSS (/usr/bin/time -v) of a replay of a raw capture and of the same
#    capture concatenated ten times, and of a compressed capture and one ten times as
#    long.
set -eu
KB=${1:-target/release/kneebench}
W=${2:-$(mktemp -d)}
mkdir -p "$W/caps"
now() { date +%s.%N; }
for s in 1 2 3 4; do
    "$KB" sim --plan grid --max-settings 20 --frames-per-setting 4 --seed "$s" \
        --out "$W/caps/s$s.kcap.zst" >/dev/null 2>&1
done
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
t0=$(now)
for s in 1 2 3 4; do
    "$KB" replay "$W/caps/s$s.kcap.zst" --out "$W/single/s$s" >/dev/null
done
t1=$(now)
"$KB" replay "$W"/caps/s1.kcap.zst "$W"/caps/s2.kcap.zst "$W"/caps/s3.kcap.zst \
    "$W"/caps/s4.kcap.zst --out "$W/batch" --jobs 2 >/dev/null
t2=$(now)
for s in 1 2 3 4; do
    for f in frames.csv summary.csv by_setting.csv trajectory.csv; do
        cmp "$W/single/s$s/$f" "$W/batch/s$s/$f"
    done
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "files identical; sequential $(echo "$t1 - $t0" | bc) s, batch on 2 workers $(echo "$t2 - $t1" | bc) s, ratio $(echo "scale=3; ($t2 - $t1) / ($t1 - $t0)" | bc)"

rss() { /usr/bin/time -v "$KB" replay "$1" --out "$2" 2>&1 >/dev/null | sed -n 's/.*Maximum resident set size (kbytes): //p'; }
"$KB" sim --plan grid --max-settings 20 --frames-per-setting 4 --out "$W/m1.kcap" >/dev/null 2>&1
for i in 1 2 3 4 5 6 7 8 9 10; do cat "$W/m1.kcap"; done >"$W/m10.kcap"
"$KB" sim --plan grid --max-settings 200 --frames-per-setting 4 --out "$W/z10.kcap.zst" >/dev/null 2>&1
for c in m1.kcap m10.kcap caps/s1.kcap.zst z10.kcap.zst; do
    echo "$c: $(stat -c %s "$W/$c") bytes, peak RSS $(rss "$W/$c" "$W/rss-$(basename "$c")") kB"
done

#!/bin/bash
# pair.sh A B ENV NET TIMED_A TIMED_B TAG [SEED]: A on core 0, B on core 1, concurrently.
A=$1 B=$2 ENV=$3 NET=$4 TA=$5 TB=$6 TAG=$7 SEED=${8:-0}
PY=${PY:-python}
PIN=${PIN:-}
cd "$(dirname "$0")"
mkdir -p results
echo "$(date +%T) $TAG start: $(uptime)" >> results/load.log
$PIN $PY bench.py --backend $A --env $ENV --net $NET --timed $TA --seed $SEED --tag $TAG --out results/$TAG.A.json > results/$TAG.A.log 2>&1 &
P1=$!
$PIN $PY bench.py --backend $B --env $ENV --net $NET --timed $TB --seed $SEED --tag $TAG --out results/$TAG.B.json > results/$TAG.B.log 2>&1 &
P2=$!
wait $P1 $P2
echo "$(date +%T) $TAG end: $(uptime)" >> results/load.log

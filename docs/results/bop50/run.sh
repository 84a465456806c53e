#!/bin/bash
# How the records in this folder were made (binary built from commit 34c06ae, dev profile, on the 2-core machine beside a CI run).
B=${SOFTPOSE:-softpose}
$B generate --count 50 --seed 31 --out data
F="--dataset data --sampler mala --steps 40 --warmup 10 --polish 10 --seed 5"
$B bop $F --out whole.csv > whole.log
$B bop $F --shard 0/2 --out s0.csv > s0.log
# shard 1: killed after 40 s, then the same command again
timeout -s KILL 40 $B bop $F --shard 1/2 --out s1.csv > s1_first.log
$B bop $F --shard 1/2 --out s1.csv > s1_resume.log
$B bop-merge s0.csv s1.csv --out merged.csv > merge.log
diff <(cut -d, -f1-6 whole.csv) <(cut -d, -f1-6 merged.csv) && echo "merged = whole but for the time column"

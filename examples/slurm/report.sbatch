#!/bin/bash
# Merge the shards once every array task has finished (submitted with
# --dependency=afterok:<array job id>).
#SBATCH --job-name=pneuhyd-report
#SBATCH --cpus-per-task=1
#SBATCH --output=fits/slurm-report-%j.log
pneuhyd report fits/shard-{1..8} --out fits
code=$?; [ "$code" -eq 0 ] || [ "$code" -eq 3 ]

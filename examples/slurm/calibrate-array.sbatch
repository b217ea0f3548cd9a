#!/bin/bash
# One shard of the main job per array task (docs/calibrate.md, "Several machines").
#SBATCH --job-name=pneuhyd-calibrate
#SBATCH --array=1-8
#SBATCH --cpus-per-task=1
#SBATCH --output=fits/slurm-%A_%a.log
pneuhyd calibrate datasets --free c_eta,v_h0,v_p0,e_oil,f_c --select air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal --out fits/shard-$SLURM_ARRAY_TASK_ID --shard $SLURM_ARRAY_TASK_ID/8 --jobs $SLURM_CPUS_PER_TASK --resume
# exit 3 (some traces flagged or failed) is a finished shard; only 1 and 2 fail the task
code=$?; [ "$code" -eq 0 ] || [ "$code" -eq 3 ]

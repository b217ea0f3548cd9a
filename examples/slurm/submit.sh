#!/bin/bash
# Submit the sharded main job and its dependent merge (run from the project directory,
# with pneuhyd on PATH).
set -euo pipefail
array=$(sbatch --parsable examples/slurm/calibrate-array.sbatch)
sbatch --parsable --dependency=afterok:"${array%%;*}" examples/slurm/report.sbatch

#!/usr/bin/env bash
# Render a shot as a Slurm job array: each array task renders one chunk of the frame list with
# `skin-frame --chunk I/N` (the same split `skin-deform --chunk` uses), resumable and with one
# progress file per task.
#
#   sbatch --array=0-3 --export=ALL,SKIN_FRAME=...,CACHE=...,MESH='shot/f.####.glb',\
#          FRAMES=1-240,OUT='shot/img.####.png',LOG_DIR=shot/logs  examples/slurm/render-shot.sbatch
#
# Task ids may start anywhere (--array=1-8 works too): I counts from 1 within the array, N is the
# array's task count. A task that fails exits with skin-frame's status (1 bad input, 2 usage,
# 3 write failed, 130/143 signalled); rerunning the array skips the frames already written.
#SBATCH --job-name=skin-shot
#SBATCH --ntasks=1
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?run this as a Slurm job array (sbatch --array=...)}"
: "${SKIN_FRAME:?the skin-frame binary}" "${CACHE:?the .skc cache}" "${MESH:?the frame meshes, with ####}"
: "${FRAMES:?the frame list, e.g. 1-240}" "${OUT:?the image path, with ####}"
n=${SLURM_ARRAY_TASK_COUNT:?}
i=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0} + 1))
log_dir=${LOG_DIR:-.}
mkdir -p "$log_dir"
exec "$SKIN_FRAME" --cache "$CACHE" --mesh "$MESH" --frames "$FRAMES" --chunk "$i/$n" \
    -o "$OUT" --skip-existing --log-json "$log_dir/progress.$i.jsonl" ${SKIN_FRAME_ARGS:-}

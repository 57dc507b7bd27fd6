#!/usr/bin/env bash
# Build the local D4RL-style Minari datasets with one command (see docs/datasets.md).
#
#   bash scripts/build_datasets.sh                       # everything, default sizes
#   STEPS=20000 DATASETS="hopper pointmaze" bash scripts/build_datasets.sh
#
# Datasets go to $MINARI_DATASETS_PATH (default ~/.minari/datasets). Existing ones are skipped
# (OVERWRITE=1 rebuilds them), so an interrupted build can be resumed.
#
# Settings (environment variables):
#   AGENTS_DIR   folder of the teacher policies (default ../shared/agents)
#   TEACHER      algorithm prefix of the locomotion teachers: tqc or sac (default tqc)
#   STEPS        transitions per locomotion dataset (default 100000; D4RL used 1M)
#   REPLAY_STEPS most training steps of a medium-replay dataset (default 1000000; training stops at the medium
#                level, D4RL's hopper / halfcheetah / walker2d medium-replay hold 402K / 202K / 302K transitions)
#   REPLAY_CHECKPOINTS  folder of the medium-replay training runs' checkpoints (default medium-replay-checkpoints):
#                each run (SB3's SAC) saves itself about every 50K steps and resumes there when the script runs again
#   MAZE_STEPS   transitions per PointMaze dataset (default 100000)
#   SMALL_STEPS  transitions of the Pendulum / MountainCar datasets (default 20000)
#   SEED         collection seed (default 0)
#   DATASETS     subset to build, among: hopper halfcheetah walker2d pointmaze pendulum mountaincar
#   LEVELS       locomotion qualities to build, among: random medium expert medium-expert medium-replay (default: all)
#   ONLY         dataset IDs to build, among those DATASETS and LEVELS select (default: all of them), e.g.
#                ONLY="local/halfcheetah/medium-v0" OVERWRITE=1 rebuilds that one dataset alone
#   OVERWRITE    1: rebuild existing datasets
#   SKIP         dataset IDs never built here, e.g. those `benchmarks/learning.py datasets` copies from the repository
#   PYTHON       python interpreter (default python)
#   EXTRA_ARGS   more arguments for every `collect`, e.g. "--no-progress --ref-episodes 20"
#   PINS         JSON file of per-dataset `collect` arguments, {"local/hopper/medium-v0": {"noise_sigma": 0.2, ...}}:
#                the learning benchmark pins its datasets' reference scores and medium noise with it
#                (benchmarks/dataset_pins.json), since both come out differently on another CPU (docs/datasets.md)
#
# Runtime on one CPU core (torch with 1 thread): about 4 min in all with STEPS=MAZE_STEPS=10000 and
# SMALL_STEPS=2000 (measured, without medium-replay); at the defaults, 515 s for the 16 datasets of
# `benchmarks/learning.py datasets` (measured before its 1M halfcheetah-random pin, which adds 3 to 14 min:
# benchmarks/results/datasets.md), plus medium-replay: a training
# run per environment (SB3's SAC at its defaults, issue #37) until it reaches the medium level: 55 min (Hopper, 125K
# steps), 56 min (HalfCheetah, 155K) and 35 min (Walker2d, 100K), measured (D4RL's buffers: 402K / 202K / 302K).
# The old MOORL-based recipe took 74 min for Hopper, 29 min for HalfCheetah and 99 min for Walker2d (docs/datasets.md; each dataset's time is printed and
# stored in its metadata).
set -euo pipefail

AGENTS_DIR="${AGENTS_DIR:-../shared/agents}"
TEACHER="${TEACHER:-tqc}"
STEPS="${STEPS:-100000}"
REPLAY_STEPS="${REPLAY_STEPS:-1000000}"
REPLAY_CHECKPOINTS="${REPLAY_CHECKPOINTS:-medium-replay-checkpoints}"
MAZE_STEPS="${MAZE_STEPS:-100000}"
SMALL_STEPS="${SMALL_STEPS:-20000}"
SEED="${SEED:-0}"
DATASETS="${DATASETS:-hopper halfcheetah walker2d pointmaze pendulum mountaincar}"
LEVELS="${LEVELS:-random medium expert medium-expert medium-replay}"
OVERWRITE="${OVERWRITE:-0}"
PYTHON="${PYTHON:-python}"
EXTRA_ARGS="${EXTRA_ARGS:-}"
PINS="${PINS:-}"
ONLY="${ONLY:-}"
SKIP="${SKIP:-}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"

overwrite_args=()
if [[ "$OVERWRITE" == "1" ]]; then
    overwrite_args=(--overwrite)
fi

exists() {
    "$PYTHON" -c "import sys; from sb3_moorl.datasets import dataset_exists; sys.exit(0 if dataset_exists(sys.argv[1]) else 1)" "$1"
}

# selected ID: whether ONLY, when set, names ID
selected() {
    [[ -z "$ONLY" || " $ONLY " == *" $1 "* ]]
}

# announce ID: say what is built next; fails (skip it) when ONLY leaves ID out, SKIP names it, or ID exists and
# OVERWRITE is not 1
announce() {
    selected "$1" || return 1
    if [[ " $SKIP " == *" $1 "* ]]; then
        echo "== $1 skipped (SKIP)"
        return 1
    fi
    if [[ "$OVERWRITE" != "1" ]] && exists "$1"; then
        echo "== $1 exists, skipped (OVERWRITE=1 rebuilds it)"
        return 1
    fi
    echo "== $1"
}

# pinned ID: the PINS file's arguments for ID, one per line ("--noise-sigma" then "0.2"); nothing without PINS.
# `sha256` and `built_on` pin what a build must hold and where it was made (the learning cells check them): no arguments
pinned() {
    [[ -n "$PINS" ]] || return 0
    "$PYTHON" -c '
import json, sys
for key, value in json.load(open(sys.argv[1])).get(sys.argv[2], {}).items():
    if key not in ("sha256", "built_on"):
        print("--" + key.replace("_", "-")); print(repr(value))' "$PINS" "$1"
}

# collect ID ARGS...: build one dataset unless it exists
collect() {
    local id="$1"
    shift
    announce "$id" || return 0
    local text pins=()
    text="$(pinned "$id")"  # an assignment, so that a broken PINS file stops the build (set -e)
    [[ -z "$text" ]] || mapfile -t pins <<< "$text"
    # shellcheck disable=SC2086  # EXTRA_ARGS is split on purpose
    "$PYTHON" -m sb3_moorl.datasets collect --id "$id" --seed "$SEED" "${overwrite_args[@]}" "$@" "${pins[@]}" $EXTRA_ARGS
}

# combine ID SOURCES...: concatenate datasets unless the result exists
combine() {
    local id="$1"
    shift
    announce "$id" || return 0
    "$PYTHON" -m sb3_moorl.datasets combine "$@" --id "$id" "${overwrite_args[@]}"
}

teacher() {
    local path="$AGENTS_DIR/$1"
    if [[ ! -f "$path" ]]; then
        echo "Teacher policy $path not found (set AGENTS_DIR)" >&2
        exit 1
    fi
    echo "$path"
}

# wanted NAME: whether DATASETS names NAME and ONLY, when set, holds one of its IDs (so that its teacher is needed)
wanted() {
    [[ " $DATASETS " == *" $1 "* ]] || return 1
    [[ -z "$ONLY" || " $ONLY " == *" local/$1/"* ]]
}

level_wanted() {
    [[ " $LEVELS " == *" $1 "* ]]
}

start=$(date +%s)

for env in Hopper HalfCheetah Walker2d; do
    name="${env,,}"
    wanted "$name" || continue
    policy="$(teacher "${TEACHER}_${env}.zip")"
    common=(--env "$env-v5" --policy "$policy")
    for level in random medium expert; do
        if level_wanted "$level"; then
            collect "local/$name/$level-v0" "${common[@]}" --steps "$STEPS" --quality "$level"
        fi
    done
    if level_wanted medium-expert; then
        # As D4RL: medium-expert = the medium dataset followed by the expert dataset
        combine "local/$name/medium-expert-v0" "local/$name/medium-v0" "local/$name/expert-v0"
    fi
    if level_wanted medium-replay; then
        # As D4RL: the replay buffer of SB3's SAC at its defaults (one gradient step per environment step, issue #37)
        # trained until it reaches the medium level (1/3) of the teacher's reference scores. Hours on a CPU:
        # checkpointed, so an interrupted build goes on where it stopped (a checkpoint of the old MOORL-based recipe
        # is refused: remove its folder)
        collect "local/$name/medium-replay-v0" "${common[@]}" --steps "$REPLAY_STEPS" --quality medium-replay \
            --checkpoint-dir "$REPLAY_CHECKPOINTS/$name"
    fi
done

if wanted pointmaze; then
    # Scripted controller (BFS over the maze cells + PD), sparse reward, goal fixed in each episode
    for maze in UMaze Medium Large; do
        collect "local/pointmaze/${maze,,}-v0" --env "PointMaze_$maze-v3" --policy maze --quality expert --steps "$MAZE_STEPS"
    done
fi

if wanted pendulum; then
    policy="$(teacher sac_Pendulum.zip)"
    collect "local/pendulum/expert-v0" --env Pendulum-v1 --policy "$policy" --quality expert --steps "$SMALL_STEPS"
fi

if wanted mountaincar; then
    policy="$(teacher sac_MountainCarContinuous.zip)"
    collect "local/mountaincar/expert-v0" --env MountainCarContinuous-v0 --policy "$policy" --quality expert --steps "$SMALL_STEPS"
fi

echo "Done in $(($(date +%s) - start)) s. Datasets:"
"$PYTHON" -c "import minari; print('\n'.join(sorted(minari.list_local_datasets())))"

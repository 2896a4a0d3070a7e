#!/usr/bin/env bash
# `make curriculum`: the packaged SC0 actor -> SC1 -> SC2 -> SC3, each stage a `make train` run
# through its own graph (config/trainer_sc<N>.yaml: its scenario, stage, sensors, reward and
# bound of 30 / 60 / 45 min), starting from the previous stage's last actor and critics
# (runs/<RUN>-sc<N-1>/actor.pt; SC1 from the packaged sc0), each with its run, bag and report,
# then one learning curve over the stages (runs/<RUN>-curriculum.png, the switches marked) and
# each stage's checks on the previous stage (runs/<RUN>-no-collapse.png, trainer.previous_check).
# TEACHER=1 adds a teacher stage after SC2 and after SC3 (config/trainer_sc<N>_teacher.yaml,
# 35 min each: the stage's actor taught by the reactive avoidance, sac.anchor_avoid_gain):
# SC1 -> SC2 -> SC2 teacher (runs/<RUN>-sc2t) -> SC3 from it -> SC3 teacher (runs/<RUN>-sc3t).
# Resumable: a stage whose final test was written (runs/<RUN>-<stage>/final_eval.json) is done and
# skipped; one that was stopped (Ctrl-C, kill -9) resumes from its checkpoint when the same
# command runs again. A stage already started (done or stopped) from another actor than this
# chain gives it (a TEACHER=1 command on the runs of a plain one: SC3 started from SC2, not from
# the SC2 teacher stage) stops the command before anything trains. Extra arguments go to every stage's
# trainer (e.g. `-p time_budget_s:=600`); REPORT_EPISODES sets the episodes of each stage's
# report (default 100).
# Expects env.sh to be sourced (the Makefile does it).
set -euo pipefail
: "${FASTRTPS_DEFAULT_PROFILES_FILE:?source env.sh first (loopback DDS profile not set)}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${RUN:-curriculum}"
again=""       # what the resume hint adds to `make curriculum RUN=...`
if [ "${TEACHER:-0}" = 1 ]; then
  stages=(sc1 sc2 sc2t sc3 sc3t)
  again=" TEACHER=1"
elif [ "${TEACHER:-0}" = 0 ]; then
  stages=(sc1 sc2 sc3)
else
  echo "[curriculum] TEACHER must be 0 or 1, got '$TEACHER'" >&2
  exit 2
fi

config_of() {   # sc2 -> config/trainer_sc2.yaml, sc2t -> config/trainer_sc2_teacher.yaml
  case "$1" in
    *t) echo "config/trainer_${1%t}_teacher.yaml" ;;
    *) echo "config/trainer_$1.yaml" ;;
  esac
}

label_of() {    # sc2 -> SC2, sc2t -> SC2 teacher
  local base="${1%t}"
  if [ "$base" = "$1" ]; then echo "${1^^}"; else echo "${base^^} teacher"; fi
}

# every stage already started (done or stopped) must have started from the actor this chain
# gives it (a resume would carry on from another start)
prev=""
for stage in "${stages[@]}"; do
  run="$RUN-$stage"
  if [ -n "$prev" ] && [ -f "runs/$run/config.json" ]; then
    started="$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))["trainer"]["init_from"])' \
        "runs/$run/config.json")"
    if [ "$started" != "$prev" ]; then
      echo "[curriculum] runs/$run was started from $started, and this chain starts" \
           "stage $(label_of "$stage") from $prev: use another RUN=, or remove runs/$run" >&2
      exit 2
    fi
  fi
  prev="runs/$run/actor.pt"
done

prev=""
runs=()
for stage in "${stages[@]}"; do
  run="$RUN-$stage"
  label="$(label_of "$stage")"
  runs+=("runs/$run")
  if [ -f "runs/$run/final_eval.json" ]; then
    echo "[curriculum] stage $label is done (runs/$run/final_eval.json): skipped"
  else
    init=()
    if [ -n "$prev" ]; then
      init=(-p "init_from:=$prev")
    fi
    echo "[curriculum] stage $label: make train RUN=$run from ${prev:-the packaged sc0 (trainer.init_from of the config)}"
    rc=0
    RUN="$run" bash scripts/train.sh -p "config:=$(config_of "$stage")" "${init[@]}" "$@" ||
        rc=$?
    if [ ! -f "runs/$run/final_eval.json" ]; then
      if [ "$rc" -eq 2 ]; then     # refused input (config, parameter, checkpoint): named above
        echo "[curriculum] stage $label was refused (trainer code 2, the error above): fix it," \
             "then the same command runs it (make curriculum RUN=$RUN$again)" >&2
        exit 2
      fi
      echo "[curriculum] stage $label stopped before its budget ended (trainer code $rc):" \
           "the same command resumes it (make curriculum RUN=$RUN$again)"
      exit 1
    fi
  fi
  prev="runs/$run/actor.pt"
done
python -m uav_agent.curve --stages "${runs[@]}" "runs/$RUN-curriculum.png"
python -m uav_agent.curve --previous "${runs[@]}" "runs/$RUN-no-collapse.png"
echo
echo "[curriculum] $RUN finished: the final test of each stage's last actor"
python - "${runs[@]}" <<'PY'
import json
import sys
for run in sys.argv[1:]:
    e = json.load(open(f'{run}/final_eval.json'))['last']
    print(f'  {run}: success {e["success"]}/{e["episodes"]}, SPL {e["spl"]:.3f}, path '
          f'efficiency {e["path_efficiency"]:.3f}, ends {e["end_reasons"]}')
PY
echo "  learning curve: runs/$RUN-curriculum.png"
echo "  previous stage through each stage's first 25 %: runs/$RUN-no-collapse.png"

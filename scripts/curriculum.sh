#!/usr/bin/env bash
# `make curriculum`: the packaged SC0 actor -> SC1 -> SC2 -> SC3, each stage a `make train` run
# through its own graph (config/trainer_sc<N>.yaml: its scenario, stage, sensors, reward and
# bound of 30 / 60 / 45 min), starting from the previous stage's last actor and critics
# (runs/<RUN>-sc<N-1>/actor.pt; SC1 from the packaged sc0), each with its run, bag and report,
# then one learning curve over the stages (runs/<RUN>-curriculum.png, the switches marked) and
# each stage's checks on the previous stage (runs/<RUN>-no-collapse.png, trainer.previous_check).
# Resumable: a stage whose final test was written (runs/<RUN>-sc<N>/final_eval.json) is done and
# skipped; one that was stopped (Ctrl-C, kill -9) resumes from its checkpoint when the same
# command runs again. Extra arguments go to every stage's trainer (e.g. `-p time_budget_s:=600`);
# REPORT_EPISODES sets the episodes of each stage's report (default 100).
# Expects env.sh to be sourced (the Makefile does it).
set -euo pipefail
: "${FASTRTPS_DEFAULT_PROFILES_FILE:?source env.sh first (loopback DDS profile not set)}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${RUN:-curriculum}"
prev=""
runs=()
for stage in sc1 sc2 sc3; do
  run="$RUN-$stage"
  runs+=("runs/$run")
  if [ -f "runs/$run/final_eval.json" ]; then
    echo "[curriculum] stage ${stage^^} is done (runs/$run/final_eval.json): skipped"
  else
    init=()
    if [ -n "$prev" ]; then
      init=(-p "init_from:=$prev")
    fi
    echo "[curriculum] stage ${stage^^}: make train RUN=$run from ${prev:-the packaged sc0 (trainer.init_from of the config)}"
    rc=0
    RUN="$run" bash scripts/train.sh -p "config:=config/trainer_$stage.yaml" "${init[@]}" "$@" ||
        rc=$?
    if [ ! -f "runs/$run/final_eval.json" ]; then
      echo "[curriculum] stage ${stage^^} stopped before its budget ended (trainer code $rc):" \
           "the same command resumes it (make curriculum RUN=$RUN)"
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

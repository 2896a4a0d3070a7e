#!/usr/bin/env bash
# The main job (`make train`): train SC0 through the ROS graph (trainer + sim + recorder as
# separate processes, lock-step, the budget of config/trainer_sc0.yaml), then score the last
# actor on the evaluation protocol (216 corner starts; 100 fresh continuous starts) and write
# the reports. Another stage: `-p config:=config/trainer_sc1.yaml` (then the report is the
# scenario's protocol: 100 seeded world draws).
# Extra arguments are ROS arguments of the trainer, e.g. `-p time_budget_s:=300 -p seed:=2`.
# REPORT_EPISODES: episodes of a stage's report (default 100; SC0 reports the 216 corners and
# 100 fresh starts).
# Expects env.sh to be sourced (the Makefile does it).
set -euo pipefail
: "${FASTRTPS_DEFAULT_PROFILES_FILE:?source env.sh first (loopback DDS profile not set)}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${RUN:-sc0_$(date +%Y%m%d_%H%M%S)}"
# a run that ends early (a dead sim, a signal) still gets the report of its last actor
rc=0
ros2 run uav_agent trainer --ros-args -p run_name:="$RUN" "$@" || rc=$?
if [ ! -f "runs/$RUN/actor.pt" ]; then
  exit "$rc"
fi
REPORT="runs/$RUN/report"
# the last actor: the learner converges, no snapshot selection is needed (actor_best.pt, kept
# by the periodic check, stays beside it and is tested in final_eval.json)
ACTOR="runs/$RUN/actor.pt"
SCENARIO="$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))["scenario"])' \
    "runs/$RUN/config.json")"
if [ "$SCENARIO" = SC0 ]; then
  ros2 run uav_agent evaluate --policy "$ACTOR" --scenario SC0 --out "$REPORT"
  ros2 run uav_agent evaluate --policy "$ACTOR" --scenario SC0 --no-corners --continuous 100 \
      --out "$REPORT/continuous"
  REPORTS="$REPORT/report.md (216 corners), $REPORT/continuous/report.md (100 fresh starts)"
else
  ros2 run uav_agent evaluate --policy "$ACTOR" --scenario "$SCENARIO" \
      --episodes "${REPORT_EPISODES:-100}" --out "$REPORT"
  REPORTS="$REPORT/report.md (${REPORT_EPISODES:-100} seeded $SCENARIO episodes)"
fi
python -m uav_agent.curve "runs/$RUN" "runs/$RUN/learning_curve.png" ||
    echo "[train] no learning curve (see the line above)"
cat <<DONE

[train] run $RUN finished
  actor checkpoint:  $ACTOR      (fly it: ros2 run uav_agent policy --ros-args -r __ns:=/uav -p checkpoint:=$ACTOR)
  best actor:        runs/$RUN/actor_best.pt (kept by the periodic check; final_eval.json)
  trainer state:     runs/$RUN/trainer.pt    (resume: make train RUN=$RUN)
  bag (all topics):  bags/$RUN/
  logs:              runs/$RUN/tb (TensorBoard), runs/$RUN/episodes.csv
  report:            $REPORTS
  learning curve:    runs/$RUN/learning_curve.png
DONE
if [ -f "runs/$RUN/bag_gap.txt" ]; then
  echo "  bag gap:           $(cat "runs/$RUN/bag_gap.txt")"
fi
if [ "$rc" -ne 0 ]; then
  echo "[train] the trainer exited with code $rc: the report is of the last actor it saved"
fi
exit "$rc"

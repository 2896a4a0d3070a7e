#!/usr/bin/env bash
# The main job (`make train`): train SC0 through the ROS graph (trainer + sim + recorder as
# separate processes, lock-step, 19 min / 200k-step budget of config/trainer_sc0.yaml), then
# score the trained actor on the evaluation protocol (216 corner starts) and write the report.
# Extra arguments are ROS arguments of the trainer, e.g. `-p time_budget_s:=300 -p seed:=2`.
# Expects env.sh to be sourced (the Makefile does it).
set -euo pipefail
: "${FASTRTPS_DEFAULT_PROFILES_FILE:?source env.sh first (loopback DDS profile not set)}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUN="${RUN:-sc0_$(date +%Y%m%d_%H%M%S)}"
ros2 run uav_agent trainer --ros-args -p run_name:="$RUN" "$@"
REPORT="runs/$RUN/report"
# the actor selected by the held-out periodic check (actor_best.pt), else the last one
ACTOR="runs/$RUN/actor_best.pt"
[ -f "$ACTOR" ] || ACTOR="runs/$RUN/actor.pt"
ros2 run uav_agent evaluate --policy "$ACTOR" --scenario SC0 --out "$REPORT"
python -m uav_agent.curve "runs/$RUN" "runs/$RUN/learning_curve.png"
cat <<DONE

[train] run $RUN finished
  actor checkpoint:  $ACTOR      (fly it: ros2 run uav_agent policy --ros-args -r __ns:=/uav -p checkpoint:=$ACTOR)
  last actor:        runs/$RUN/actor.pt
  trainer state:     runs/$RUN/trainer.pt    (resume: make train RUN=$RUN)
  bag (all topics):  bags/$RUN/
  logs:              runs/$RUN/tb (TensorBoard), runs/$RUN/episodes.csv
  report:            $REPORT/report.md (metrics table and PNG plots)
  learning curve:    runs/$RUN/learning_curve.png
DONE

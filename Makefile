# uav_rl: the two commands of the README are `make train` and `make test`.
SHELL := /bin/bash
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ENV := source $(ROOT)/env.sh

.PHONY: setup test test-fast lint train curriculum demo bench clean

## create .venv, install pinned requirements, repair wheel CMake paths, colcon build
setup:
	@bash scripts/setup.sh

## set up, then run the whole test suite (multi-process tests inside a private netns with only lo)
test: setup
	@$(ENV) && bash scripts/run_tests.sh $(PYTEST_ARGS)

## core unit tests only (no ROS processes)
test-fast: setup
	@$(ENV) && bash scripts/run_tests.sh -m "not ros" $(PYTEST_ARGS)

lint: setup
	@$(ENV) && flake8 src tests scripts --max-line-length 99 --exclude build,install,log

## set up, then the main job: train SC0 through the graph, record the bag, write the report
train: setup
	@$(ENV) && RUN=$(RUN) bash scripts/train.sh $(ARGS)

## set up, then the curriculum: packaged sc0 -> SC1 -> SC2 -> SC3 through their graphs (resumable;
## TEACHER=1: a teacher stage after SC2 and after SC3)
curriculum: setup
	@$(ENV) && RUN=$(RUN) TEACHER=$(TEACHER) bash scripts/curriculum.sh $(ARGS)

## set up, then bring up the demo graph for a few seconds (talker + listener via the launcher)
demo: setup
	@$(ENV) && { timeout -s INT 8 ros2 launch src/uav_common/launch/demo.yaml || [ $$? -eq 124 ]; }

## every benchmark script, one after the other (figures of the README)
bench: setup
	@$(ENV) && for b in sim bag encoder agent; do python scripts/bench_$$b.py || exit 1; done

clean:
	rm -rf build install log

#!/usr/bin/env python3
"""Train in-process (World + SAC, no ROS graph) from the main config with overrides.

The experiments of the learner sweep (docs/learner_sweep.md; e1-e12) ran as, e.g.::

    python scripts/train_in_process.py e11-mirror \\
        '{"sac": {"augment_mirror": true, "lr_decay_steps": 118000},
          "trainer": {"total_steps": 120000}}'

Starts from ``config/trainer_sc0.yaml`` (``--base``), then sets ``run_dir runs/exp``,
``run_name NAME``, ``eval_every_steps 10000``, ``time_budget_s 0`` and ``log_every_s 60``,
then merges the JSON overrides (nested keys as in the YAML). Prints progress and the final
216-corner test; files as any run under ``runs/exp/NAME/``.
"""
import argparse
import json
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _merge(base, over):
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value
    return base


def main():
    from uav_agent.config import agent_config_from_dict
    from uav_agent.session import summary_text, train_in_process
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('name', help='run name (runs/exp/NAME)')
    parser.add_argument('overrides', nargs='?', default='{}', help='JSON overrides')
    parser.add_argument('--base', default=str(ROOT / 'config' / 'trainer_sc0.yaml'))
    args = parser.parse_args()
    data = yaml.safe_load(Path(args.base).read_text())
    _merge(data, {'trainer': {'run_dir': 'runs/exp', 'run_name': args.name,
                              'eval_every_steps': 10000, 'time_budget_s': 0,
                              'log_every_s': 60}})
    _merge(data, json.loads(args.overrides))
    summary = train_in_process(agent_config_from_dict(data, source=args.base),
                               log=lambda text: print(text, flush=True))
    print('\n'.join(summary_text(summary)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

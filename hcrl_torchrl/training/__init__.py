"""What the training scripts share: config checks, the run (dir, logging, eval, checkpoints), agents."""

from .agents import (CPOAgent, PPOAgent, SACAgent, make_collector, make_multiplier, make_onpolicy_agent,
                     make_replay_buffer)
from .config import CONSTRAINTS, check_config
from .run import Run, evaluate

__all__ = ["CONSTRAINTS", "CPOAgent", "PPOAgent", "make_onpolicy_agent", "Run", "SACAgent", "check_config", "evaluate", "make_collector",
           "make_multiplier", "make_replay_buffer"]

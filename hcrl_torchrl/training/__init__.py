"""Training: the config check, the run directory (logging, evaluation, checkpoints, resume), the two agents
(DSAC-T and PPO with any registered constraint method), the training loop both scripts share, experiment
campaigns and reports."""

from .agents import (ActorRule, CPOAgent, PPOAgent, PPOSettings, SACAgent, SACSettings, make_agent, make_multiplier,
                     make_onpolicy_agent)
from .hooks import LoopHook, PhaseTimer
from .components import make_collector, make_replay_buffer
from .config import check_config
from .loop import train
from .run import Run, evaluate

__all__ = ["ActorRule", "CPOAgent", "LoopHook", "PPOAgent", "PPOSettings", "PhaseTimer", "Run", "SACAgent",
           "SACSettings", "check_config", "evaluate", "make_agent", "make_collector", "make_multiplier",
           "make_onpolicy_agent", "make_replay_buffer", "train"]

"""MBPF and its three improvements, composed by ``pipeline.plan``."""

from mbpf_uav.planner.config import DensifyConfig, PlannerConfig, SnakeConfig, TightenConfig
from mbpf_uav.planner.pipeline import PlanResult, PlanStatus, gate, plan, plan_scenario

__all__ = ["DensifyConfig", "PlanResult", "PlanStatus", "PlannerConfig", "SnakeConfig", "TightenConfig", "gate", "plan", "plan_scenario"]

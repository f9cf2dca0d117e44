"""pfbench: OMPL planners with learned samplers, the node-budget benchmark, Table 1 and Fig. 4."""

from __future__ import annotations

from pfbench.planners import PlanResult, parse_planner, register_planner, run_planner

__all__ = ["PlanResult", "parse_planner", "register_planner", "run_planner"]

"""Planning with a semantic world model: task specs, the value V^{T,c}, MPPI and gradient planners,
and the closed-loop agent that executes a few actions and replans."""

from swmctl.planning.base import PlanResult, Planner, get_planner, planner_names
from swmctl.planning.spec import Subgoal, TaskSpec, Term, load_task_spec
from swmctl.planning.value import ValueFunction

__all__ = ["PlanResult", "Planner", "get_planner", "planner_names", "Subgoal", "TaskSpec", "Term",
           "load_task_spec", "ValueFunction"]

"""The vocabulary of splinenav: pydantic models for files and wire messages (the contract)."""

from schemas.common import Bounds, Circle, Finite, PlanStatus, Point
from schemas.params import CostWeights, PlannerParams
from schemas.plan import CostTerms, PlanResult
from schemas.scenario import AddCircle, MoveCircle, ObstacleEvent, RemoveCircle, Scenario, load_scenario

__all__ = [
    "AddCircle",
    "Bounds",
    "Circle",
    "CostTerms",
    "CostWeights",
    "Finite",
    "MoveCircle",
    "ObstacleEvent",
    "PlanResult",
    "PlanStatus",
    "PlannerParams",
    "Point",
    "RemoveCircle",
    "Scenario",
    "load_scenario",
]

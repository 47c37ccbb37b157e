"""Safety: the supervisor's rules between the law and every robot (``supervisor``), the check before
moving (``check``), and the faults a test can inject (``faults``). See docs/safety.md."""

from .batch import BatchSupervisor
from .supervisor import RULES, STUDY_LIMITS, Rule, SafetyLimits, Supervisor, Trip

__all__ = ["RULES", "Rule", "SafetyLimits", "Supervisor", "BatchSupervisor", "Trip", "STUDY_LIMITS"]

"""Curricula by name: importing this package registers every built-in one."""
from teacher_service.curricula import baselines, cp_drl, currot  # noqa: F401  (registration)
from teacher_service.curricula.base import CURRICULA, Curriculum, make_curriculum

__all__ = ["CURRICULA", "Curriculum", "make_curriculum"]

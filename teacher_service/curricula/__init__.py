"""Curricula by name: every built-in one, its named switches, and where its factory lives.

Light on purpose: a job's methods and switches are checked without loading torch (or POT, which
loads it); a curriculum's module is imported when one is built.
"""
from teacher_service.curricula.base import (
    CURRICULA,
    Curriculum,
    make_curriculum,
    offered_curricula,
    register,
    registered,
    resolve_switches,
)
from teacher_service.curricula.switches import (
    ACLSwitches,
    ALPGMMSwitches,
    CPDRLSwitches,
    CurrotSwitches,
    GoalGANSwitches,
    PLRSwitches,
    SPRLSwitches,
    Switches,
    VDSSwitches,
)

register("cp_drl", CPDRLSwitches, "teacher_service.curricula.cp_drl:make_cp_drl")
register("currot", CurrotSwitches, "teacher_service.curricula.currot:make_currot")
register("random", Switches, "teacher_service.curricula.baselines:make_random")
register("default", Switches, "teacher_service.curricula.baselines:make_default")
register("acl", ACLSwitches, "teacher_service.curricula.acl:make_acl")
register("alp_gmm", ALPGMMSwitches, "teacher_service.curricula.alp_gmm:make_alp_gmm")
register("sprl", SPRLSwitches, "teacher_service.curricula.sprl:make_sprl")
register("goal_gan", GoalGANSwitches, "teacher_service.curricula.goal_gan:make_goal_gan")
register("plr", PLRSwitches, "teacher_service.curricula.plr:make_plr")
register("vds", VDSSwitches, "teacher_service.curricula.vds:make_vds")
register("sequence", Switches, "teacher_service.curricula.baselines:make_sequence", offered=False)  # delivery tests

__all__ = ["CURRICULA", "Curriculum", "make_curriculum", "offered_curricula", "registered", "resolve_switches"]

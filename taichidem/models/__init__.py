"""Contact models composed of pluggable terms (one per slot: normal, damping, cohesion, tangential,
rolling, twisting). See ARCHITECTURE.md for how to add a term."""
from .base import ContactModel, Term, SLOTS
from .normal import NormalHertz, NormalHooke
from .damping import DampingRestitution
from .tangential import TangentialMindlin, TangentialRegularizedCoulomb

__all__ = ["ContactModel", "Term", "SLOTS", "NormalHertz", "NormalHooke", "DampingRestitution",
           "TangentialMindlin", "TangentialRegularizedCoulomb", "hertz_mindlin"]


def hertz_mindlin(**kw) -> ContactModel:
    """EDEM-style Hertz–Mindlin (no slip): NormalHertz + DampingRestitution + TangentialMindlin,
    plus any further slots given as keywords (rolling=..., cohesion=...)."""
    return ContactModel(normal=NormalHertz(), damping=DampingRestitution(), tangential=TangentialMindlin(), **kw)

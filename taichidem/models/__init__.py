"""Contact models composed of pluggable terms (one per slot: normal, damping, cohesion, tangential,
rolling, twisting). Every term class registers itself under its declared ``name`` when it is defined
(:func:`registered_terms`); the study files, the model checks and the list-layout choice read those
declarations. See ARCHITECTURE.md, "Adding a contact term"."""
from .base import ContactModel, Term, SLOTS, DECLARATIONS, SLOT_DECLARATIONS, registered_terms, term_class
from .normal import NormalHertz, NormalHooke
from .damping import DampingRestitution
from .tangential import TangentialMindlin, TangentialRegularizedCoulomb
from .cohesion import NormalJKR, NormalDMT, CohesionConstantAdhesion, CohesionSJKR
from .rolling import RollingConstantTorque, RollingEPSD
from .twisting import TwistingSDS
from .liquid_bridge import CohesionLiquidBridge
from .liquid import relative_humidity_to_moisture, moisture_to_bridge_volume
from .drag import GasDrag

__all__ = ["ContactModel", "Term", "SLOTS", "DECLARATIONS", "SLOT_DECLARATIONS", "registered_terms", "term_class",
           "NormalHertz", "NormalHooke", "DampingRestitution",
           "TangentialMindlin", "TangentialRegularizedCoulomb", "hertz_mindlin",
           "NormalJKR", "NormalDMT", "CohesionConstantAdhesion", "CohesionSJKR", "RollingConstantTorque",
           "RollingEPSD", "TwistingSDS", "CohesionLiquidBridge", "relative_humidity_to_moisture",
           "moisture_to_bridge_volume", "GasDrag"]


def hertz_mindlin(**kw) -> ContactModel:
    """EDEM-style Hertz–Mindlin (no slip): NormalHertz + DampingRestitution + TangentialMindlin,
    plus any further slots given as keywords (rolling=..., cohesion=...)."""
    return ContactModel(normal=NormalHertz(), damping=DampingRestitution(), tangential=TangentialMindlin(), **kw)

"""scdd: real-time dynamics of elastic parallel robots (SCDD), generated as embedded C.

    import scdd
    robot = scdd.load("five_bar")
    qdd = robot.forward(q, qd, tau, method="scdd")
"""
from .description import DescriptionError, load as load_description
from .robot import METHODS, INTEGRATORS, Robot, ScddError, load
from .robot import ClosureWarning, ParameterError

__all__ = ["load", "load_description", "Robot", "ScddError", "DescriptionError", "METHODS", "INTEGRATORS",
           "ClosureWarning", "ParameterError"]
__version__ = "0.1.0"

"""scdd: real-time dynamics of elastic parallel robots (SCDD), generated as embedded C.

    import scdd
    robot = scdd.load("five_bar")
    qdd = robot.forward(q, qd, tau, method="scdd")
"""
from .description import DescriptionError, load as load_description
from .robot import METHODS, INTEGRATORS, Robot, ScddError, load

__all__ = ["load", "load_description", "Robot", "ScddError", "DescriptionError", "METHODS", "INTEGRATORS"]
__version__ = "0.1.0"

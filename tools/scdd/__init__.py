"""scdd: real-time dynamics of elastic parallel robots (SCDD), generated as embedded C.

    import scdd
    robot = scdd.load("five_bar")
    qdd = robot.forward(q, qd, tau, method="scdd")

The package's parts, each importing only the ones listed before it (pytests/test_architecture.py):

    errors, vocabulary, resources, outputs   every error; the names of methods, integrators, sizes;
                                             where the C and data are; how outputs are written
    model/       the robot description, its geometry and kinematics, the symbolic tape, import
    generator/   the C generation from templates, its linear algebra and operation counts
    runtime/     the build cache, Robot (the generated C through cffi), states, trajectories
    logs/        the loop's LCM messages and logs, read as measured data
    analysis/    measured data, model effects, synthetic data, the diagnosis
    loop/        the simulated real-time loop over LCM (scdd hil)
    verify/      the numerical battery, peers, float checks, the emulated target, fuzzing
    bench/       benchmarks and operation-count tables
    cli          the command line (scdd ...)
"""
from .errors import ClosureWarning, DescriptionError, ParameterError, ScddError, StatusError
from .model.description import load as load_description
from .runtime.robot import INTEGRATORS, METHODS, Robot, load

__all__ = ["load", "load_description", "Robot", "ScddError", "StatusError", "DescriptionError", "METHODS",
           "INTEGRATORS", "ClosureWarning", "ParameterError"]
__version__ = "0.1.0"

"""Every error scdd raises, in one place. All derive from ``ScddError``; each also derives from the
built-in exception a caller would expect (``ValueError`` for bad input, ``OSError`` for an output
that is not written, ``RuntimeError`` for a run that failed), so ``except ValueError`` keeps
working where it did.

    ScddError
      DescriptionError (ValueError)       a robot description that cannot be used (file, field, what is allowed)
        ImportModelError                  an MJCF or URDF file that cannot become a description
      StatusError (RuntimeError)          an error code returned by the generated C (.code, .message, .where)
        ParameterError (ValueError)       a parameter not finite or outside its physical range (.field, .entry)
      BuildError (RuntimeError)           the generated code did not compile
      TemplateContextError (ValueError)   a template read a name its context does not have
      OutputError (OSError)               an output that is not written (a link, an existing file without --force)
      EffectError (ValueError)            an unknown model effect or a parameter outside the physics
      MeasuredDataError (ValueError)      malformed measured data (a CSV, an LCM log)
      DiagnoseError (ValueError)          data or a robot that does not allow a diagnosis
      HilError (RuntimeError)             the loop could not be built or run
        HilUsageError, HilRefused         refused before anything runs (command line: exit 2)
        HilBudgetError                    a run over its deadline budget (command line: exit 3)
      TargetError (RuntimeError)          a run on the emulated Cortex-M4F failed
      SanitizerFailure (RuntimeError)     a sanitizer report or a broken contract

And one warning: ClosureWarning (UserWarning), a configuration whose closure error passes the
description's tolerance (the C flag SCDD_WARN_CLOSURE_ERROR).

The command line prints ``scdd CMD: message`` for each and exits with a code per kind (``scdd
--help``); ``--debug`` shows the traceback."""
from __future__ import annotations


class ScddError(Exception):
    """The base of every error scdd raises."""


class DescriptionError(ScddError, ValueError):
    """A robot description that cannot be used. The message names file, field and what is allowed."""


class ImportModelError(DescriptionError):
    """A model file that cannot become a description; the message names file, element and what is allowed."""


class StatusError(ScddError, RuntimeError):
    """An error code returned by the generated C, with its message."""

    def __init__(self, code: int, message: str, where: str):
        super().__init__(f"{where}: {message} (scdd error {code})")
        self.code = code
        self.message = message
        self.where = where

    def __reduce__(self):  # picklable (it crosses process pools), extra attributes kept
        return (self.__class__, (self.code, self.message, self.where), self.__dict__)


class ParameterError(StatusError, ValueError):
    """A parameter that is not finite or outside its physical range (<robot>_check_params_at):
    ``field`` (the params struct's field), ``entry`` (its flat index), ``value``."""

    def __init__(self, code: int, message: str, where: str, field: str = "", entry: int = -1, value=None):
        super().__init__(code, message, where)
        self.field, self.entry, self.value = field, entry, value


class BuildError(ScddError, RuntimeError):
    """The generated code did not compile (a generator bug: please report it with the robot file)."""


class TemplateContextError(ScddError, ValueError):
    """A template read a name that its context does not have (or a template is missing)."""


class OutputError(ScddError, OSError):
    """An output that is not written: a link, an existing file without --force, another robot's folder."""


class EffectError(ScddError, ValueError):
    """An unknown effect or a parameter outside what the physics allows."""


class MeasuredDataError(ScddError, ValueError):
    """Malformed measured data; the message names the file and what is wrong."""


class DiagnoseError(ScddError, ValueError):
    """The data or the robot does not allow a diagnosis; the message says why."""


class HilError(ScddError, RuntimeError):
    """The loop could not be built or run (missing LCM, no network namespace, a process failed)."""


class HilUsageError(HilError):
    """An argument the loop cannot run with (a trajectory the robot has none of, a plant-only run
    outside a loopback-only network namespace): refused before anything runs (command line: exit 2)."""


class HilRefused(HilError):
    """The loop cannot hold its rate (substeps x measured work per step against the period):
    refused before anything runs (command line: exit 2)."""


class HilBudgetError(HilError):
    """The run ended but missed more deadlines than its budget or lost states or commands; the
    figures are in the message and in metrics.json ``budget`` (command line: exit 3)."""


class TargetError(ScddError, RuntimeError):
    """The target run could not be built, did not finish, faulted or disagreed with its calibration."""


class SanitizerFailure(ScddError, RuntimeError):
    """A sanitizer report or a broken contract; the message carries the program's output."""


class ClosureWarning(UserWarning):
    """forward, inverse or jacobian got a configuration whose closure error passes the tolerance
    the description implies (<ROBOT>_VALID_CLOSURE, 0.1 % of the robot's length scale): the
    results are those of that unclosed state (forward: Baumgarte pulling it back, or nothing;
    inverse, jacobian: the configuration Newton closes it to). A warning, not an error, as the C
    flag SCDD_WARN_CLOSURE_ERROR is; ``warnings.simplefilter("error", scdd.ClosureWarning)`` makes
    it one."""

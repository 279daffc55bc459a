"""The wheel's build hook: the C at the repository's top level (include/, lib/, firmware_sim/,
pytests/c/) goes into the package as scdd/_csrc/, where scdd.resources finds it once installed.
An editable install gets none of it: it reads the checkout's own files."""
from hatchling.builders.hooks.plugin.interface import BuildHookInterface

C_FOLDERS = ("include", "lib", "firmware_sim", "pytests/c")


class CSourcesHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version, build_data):
        if version == "editable":
            return
        for folder in C_FOLDERS:
            build_data["force_include"][folder] = f"scdd/_csrc/{folder}"

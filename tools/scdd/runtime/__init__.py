"""The runtime binding: the build cache (compiling the generated C into a shared library), Robot
(the generated C through cffi), the C enumerations, random states and reference trajectories."""

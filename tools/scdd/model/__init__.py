"""The robot model: the description (TOML, checked on load), its numeric geometry and kinematics,
the symbolic tape the generator differentiates, rotations, and import from MJCF and URDF.
The reference robots are in robots/."""

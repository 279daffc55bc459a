"""Verification: the numerical battery (`scdd validate`), the stable step, the peers (Pinocchio,
MuJoCo), the float checks, the runs on the emulated Cortex-M4F, the fuzz and sanitizer runs and
the reproduction of the chapter's figures."""

"""The simulated real-time loop: plant and controller as separate processes over LCM (`scdd hil`)."""

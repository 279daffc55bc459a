"""Measured data and what the simulation gets wrong: reading data, the model's effects (the
extensions a diagnosis can name), synthetic datasets, and the diagnosis."""

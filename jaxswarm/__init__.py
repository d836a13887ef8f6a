"""jaxswarm: multi-UAV pursuit-evasion and Shapley mean-field MARL in JAX."""

__version__ = "0.1.0"

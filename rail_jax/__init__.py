"""rail_jax: Risk-Averse Imitation Learning (Santara et al.) on Brax/MJX, end to end in JAX."""

__version__ = "0.1.0"

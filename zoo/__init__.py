"""GraspZoo: a Lightning + Hydra experiment platform and model zoo for robotic grasp learning."""
from zoo.registry import load, models

__version__ = "0.1.0"
__all__ = ["load", "models", "__version__"]

"""Physics and numerics of the hydraulically controlled translational VDOP (Celebi 2013)."""

MODEL_VERSION = "1.1.0"  # 1.1: metrics on the densely sampled solution

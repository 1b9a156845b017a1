"""Physics and numerics of the hydraulically controlled translational VDOP (Celebi 2013)."""

MODEL_VERSION = "1.0.0"

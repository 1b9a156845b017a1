"""Physics and numerics of the hydraulically controlled translational VDOP (Celebi 2013)."""

MODEL_VERSION = "1.2.0"  # 1.1: metrics on the densely sampled solution; 1.2: combined window law by default,
# window velocity columns, zero-force stop release, open-from-start flags, max_speed_rpm (CHANGELOG.md)

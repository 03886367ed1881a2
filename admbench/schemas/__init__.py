"""The one definition of a scene: in-memory type, Arrow schema, MCAP channel schemas, version."""

from admbench.schemas.scene import (
    NUM_FUTURE,
    NUM_HISTORY,
    NUM_STEPS,
    OBJECT_TYPES,
    TURN_DIRECTIONS,
    Scene,
)

__all__ = ["NUM_FUTURE", "NUM_HISTORY", "NUM_STEPS", "OBJECT_TYPES", "TURN_DIRECTIONS", "Scene"]

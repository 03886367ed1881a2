"""The one definition of a scene: in-memory type, Arrow schema, MCAP channel schemas, version."""

from admbench.scene.contract import (
    NUM_FUTURE,
    NUM_HISTORY,
    NUM_STEPS,
    OBJECT_TYPES,
    TURN_DIRECTIONS,
    Scene,
)

__all__ = ["NUM_FUTURE", "NUM_HISTORY", "NUM_STEPS", "OBJECT_TYPES", "TURN_DIRECTIONS", "Scene"]

"""Typed, validated configuration: missions (companion side); plants are ``sitl.plantconfig``.

Every key has a spec: type, range, default, unit. Loading checks every key and raises
:class:`ConfigError` naming the file, the key, the value and what is allowed; the CLI
turns that into one line on stderr and exit code 2. The pieces: :mod:`.schema` (specs,
coercion, the error), :mod:`.yamlload` (reading a hostile YAML file safely),
:mod:`.mission` (the mission schema and records). The names below are their public ones.
"""

from offboard.config.mission import (
    GeofenceConfig,
    LandingConfig,
    LinkConfig,
    Mission,
    SafetyConfig,
    TakeoffConfig,
    VehicleConfig,
    load_mission,
)
from offboard.config.schema import REQUIRED, ConfigError, Schema, Spec, validate
from offboard.config.yamlload import cross_check, load, load_yaml

__all__ = ["REQUIRED", "ConfigError", "GeofenceConfig", "LandingConfig", "LinkConfig",
           "Mission", "SafetyConfig", "Schema", "Spec", "TakeoffConfig", "VehicleConfig",
           "cross_check", "load", "load_mission", "load_yaml", "validate"]

"""The MAVLink link: the only part of the companion that imports pymavlink."""

"""Default configurations shipped with irmap (YAML files beside this module)."""

"""The viser browser viewer."""

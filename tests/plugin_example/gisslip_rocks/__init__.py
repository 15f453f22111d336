"""An example gisslip layer plugin: rock abundance maps (docs/plugins.md)."""

"""Layer plugins (entry-point group ``gisslip.layers``)."""

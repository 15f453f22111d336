"""gisslip for QGIS: a Processing provider running the gisslip command line (see metadata.txt)."""


def classFactory(iface):  # noqa: N802 - QGIS's plugin entry point
    from .plugin import GisslipPlugin

    return GisslipPlugin(iface)

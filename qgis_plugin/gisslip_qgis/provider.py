"""The Processing provider "gisslip" and its setting: the gisslip executable to run."""

from qgis.core import QgsProcessingProvider

from .runner import EXECUTABLE_SETTING


class GisslipProvider(QgsProcessingProvider):
    def id(self):
        return "gisslip"

    def name(self):
        return "gisslip"

    def longName(self):  # noqa: N802
        return "gisslip: Mars rover slip from thermal inertia"

    def load(self):
        from processing.core.ProcessingConfig import ProcessingConfig, Setting

        ProcessingConfig.settingIcons[self.name()] = self.icon()
        ProcessingConfig.addSetting(Setting(self.name(), EXECUTABLE_SETTING,
                                            "gisslip executable (empty: the one on PATH)", "",
                                            valuetype=Setting.FILE))
        ProcessingConfig.readSettings()
        self.refreshAlgorithms()
        return True

    def unload(self):
        from processing.core.ProcessingConfig import ProcessingConfig

        ProcessingConfig.removeSetting(EXECUTABLE_SETTING)

    def loadAlgorithms(self):  # noqa: N802
        from .algorithms import ALGORITHMS

        for alg in ALGORITHMS:
            self.addAlgorithm(alg())

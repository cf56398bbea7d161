"""A formulation written outside driftlab against its contract, in one module: Baumgarte's
feedback critically damped (zeta = 1), one gain fewer to choose. Its compiled version is
Baumgarte's kernels, declared again here: ``zeta`` is one of the settings they read.
tests/test_formulation_contract.py registers it with one line."""

from simulate.formulations.baumgarte import Baumgarte


class CriticalBaumgarte(Baumgarte):
    name = "baumgarte-critical"
    summary = "baumgarte critically damped (zeta = 1): the one gain omega"
    options = tuple(option for option in Baumgarte.options if option.name == "omega")
    kernels = Baumgarte.kernels

    def __init__(self, model, p, **options):
        super().__init__(model, p, **options)
        self.settings["zeta"] = 1.0

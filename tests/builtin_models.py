"""The scenario readers with the bridge's built-in models, as the application calls them."""
from bridgelift.catalogue import BUILTIN
from bridgelift.master import loader, scenario_check, ssp_reader


def load(path, fmu_dir=None, **settings):
    """loader.load with catalogue=BUILTIN."""
    return loader.load(path, fmu_dir, catalogue=BUILTIN, **settings)


def load_ssp(path, **settings):
    """ssp_reader.load_ssp with catalogue=BUILTIN."""
    return ssp_reader.load_ssp(path, catalogue=BUILTIN, **settings)


def check(path, data, **options):
    """scenario_check.check with catalogue=BUILTIN."""
    return scenario_check.check(path, data, catalogue=BUILTIN, **options)

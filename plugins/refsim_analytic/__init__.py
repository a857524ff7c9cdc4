"""Built-in refsim plugin: the closed-form `analytic` method."""
from refsim.hookspecs import hookimpl

from .method import AnalyticMethod


@hookimpl
def refsim_register_methods():
    return [AnalyticMethod]

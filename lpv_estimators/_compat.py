"""The private module paths of version 0.2.0 and before, for old pickles.

A pickle (or joblib file) names the module of every object it holds; the
fitted estimators and their policies lived in flat private modules
(``lpv_estimators._lpv``, ``lpv_estimators._policy``, ...) until the package
was laid out in subpackages. :class:`RenamedModules` answers an import of an
old path with the module that holds the code today, so those files still load.
Nothing in the package imports the old paths; new code should not either.
"""

import importlib
import importlib.abc
import importlib.util
import sys

#: old private module -> the module that holds its code now
RENAMED = {
    "_base": "_core.base", "_em": "_core.em", "_lmi_2x2": "_core.lmi_2x2",
    "_lmi_barrier": "_core.lmi_barrier", "_stable_qp": "_core.stable_qp",
    "_threads": "_core.threads", "_units": "_core.units", "_validation": "_core.validation",
    "_gaussian": "policy.gaussian", "_lyapunov": "policy.lyapunov", "_policy": "policy.fitted",
    "_policy_eval": "policy.evaluator", "_rollout": "policy.rollout",
    "_sequence_rollout": "policy.sequence_rollout", "_warp": "policy.warp",
    "_warped_policy": "policy.warped",
    "_lpv": "lpv.estimator", "_lpv_em": "lpv.em", "_features": "lpv.features",
    "_hinge_barrier": "lpv.hinge_barrier", "_warp_fit": "lpv.warp_fit",
    "_hmm": "hmm.estimator", "_hmm_em": "hmm.em", "_hmm_passes": "hmm.passes",
    "_handovers": "hmm.handovers", "_stops": "hmm.stops",
    "_seds": "seds.estimator", "_seds_opt": "seds.opt",
}


class _Existing(importlib.abc.Loader):
    """Loads an old path as the (imported) module of its new path."""

    def __init__(self, target):
        self.target = target

    def create_module(self, spec):
        module = importlib.import_module(self.target)
        self.spec = module.__spec__
        return module

    def exec_module(self, module):
        # the import system has just set __spec__ to the old path's: the module keeps its own
        module.__spec__ = self.spec


class RenamedModules(importlib.abc.MetaPathFinder):
    """Finds ``package._old`` as the module that :data:`RENAMED` names."""

    def __init__(self, package):
        self.package = package

    def find_spec(self, fullname, path=None, target=None):
        head, _, old = fullname.rpartition(".")
        if head != self.package or old not in RENAMED:
            return None
        return importlib.util.spec_from_loader(
            fullname, _Existing(f"{self.package}.{RENAMED[old]}"))


def install(package):
    """Register the finder once for ``package`` (the top-level package's name).

    It goes first on ``sys.meta_path``, so that a stale copy of an old module
    left elsewhere on the path (an editable or an older install) cannot shadow
    the code it was renamed to.
    """
    if not any(isinstance(f, RenamedModules) for f in sys.meta_path):
        sys.meta_path.insert(0, RenamedModules(package))

"""SolverOptions grouped by concern: every field in exactly one group, with the same default;
the groups check their fields; the flat form and the groups give the same options."""
from dataclasses import fields, replace

import pytest

from flexdlcc.solver import SolverOptions
from flexdlcc.solver import OPTION_GROUPS, StageOptions, TrustRegionOptions, VerificationOptions


def test_the_groups_partition_the_fields_with_their_defaults():
    flat = {f.name: f.default for f in fields(SolverOptions)}
    grouped = [(f.name, f.default) for cls in OPTION_GROUPS.values() for f in fields(cls)]
    assert sorted(n for n, _ in grouped) == sorted(flat)
    assert all(flat[n] == d for n, d in grouped)
    for cls in OPTION_GROUPS.values():
        assert cls.__doc__ and len(cls.__doc__.split()) > 10, cls


def test_flat_fields_and_groups_are_the_same_options():
    opt = SolverOptions(rho=5e3, expand_ratio=0.5, verify=False, mode_continuation=[1])
    assert opt.subproblem.rho == 5e3 and opt.trust_region.expand_ratio == 0.5
    assert opt.verification == VerificationOptions(verify=False)
    assert opt.stages == StageOptions(mode_continuation=(1,))
    same = SolverOptions.from_groups(TrustRegionOptions(expand_ratio=0.5), VerificationOptions(verify=False),
                                     rho=5e3, mode_continuation=[1])
    assert same == opt
    assert replace(opt, rho=1.0).subproblem.rho == 1.0
    with pytest.raises(ValueError, match="expected option groups"):
        SolverOptions.from_groups(opt)


def test_a_group_checks_its_own_fields():
    with pytest.raises(ValueError, match="correction must be one of projection, lp, none"):
        TrustRegionOptions(correction="newton")
    with pytest.raises(ValueError, match="correction must be one of projection, lp, none"):
        SolverOptions(correction="newton")
    with pytest.raises(ValueError, match="mode_continuation must be increasing"):
        StageOptions(mode_continuation=[2, 1])

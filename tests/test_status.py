"""One status vocabulary (issue 29): a name means one code in every status enum, and a
checkpoint chunk whose codes had other names when it was written is recomputed, never
reinterpreted. No integration here: the chunk loop runs on a stand-in ``compute``."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

import jaxphase as jp
from jaxphase import _checkpoint as ck
from jaxphase._files import save_npz

ENUMS = (jp.CycleStatus, jp.PhaseStatus, jp.PRCStatus, jp.HybridStatus, jp.ReturnStatus)


def _all_subclasses(cls):
    out = set()
    for c in cls.__subclasses__():
        out |= {c} | _all_subclasses(c)
    return out


def test_every_status_enum_is_listed():
    # a new enum must join the vocabulary check below
    assert _all_subclasses(jp.StatusEnum) == set(ENUMS)


def test_one_name_one_code_across_enums():
    code_of: dict[str, tuple[int, str]] = {}
    for e in ENUMS:
        for name, member in e.__members__.items():  # aliases (SUCCESS) included
            if name in code_of:
                want, where = code_of[name]
                assert int(member) == want, f"{e.__name__}.{name} = {int(member)}, {where} {want}"
            else:
                code_of[name] = (int(member), e.__name__)
    # the codes that changed in issue 29, and the ones that stay
    assert code_of["SOLVER_FAILED"][0] == 5 and jp.PRCStatus.SOLVER_FAILED == 5
    assert code_of["MAX_SEGMENTS"][0] == 8 and jp.PhaseStatus.MAX_SEGMENTS == 8
    assert jp.HybridStatus.MAX_SEGMENTS == 8
    assert code_of["SUCCESS"][0] == code_of["OK"][0] == code_of["CONVERGED"][0] == 0
    # within one enum, one code has one (printed) name
    for e in ENUMS:
        canonical = [int(m) for m in e]
        assert len(canonical) == len(set(canonical)), e


def test_run_codes_are_phase_codes():
    # the belt's phase kernels hand a run's codes on unchanged: each must be PhaseStatus's
    for m in jp.HybridStatus:
        want = "CONVERGED" if m.name == "OK" else m.name
        assert jp.PhaseStatus(int(m)).name == want, m


def test_the_docs_table_lists_every_member():
    text = open(os.path.join(os.path.dirname(__file__), "..", "docs", "conventions.md")).read()
    row = {line.split("|")[1].strip(" `"): line for line in text.splitlines() if "| `" in line}
    for e in ENUMS:
        cells = [c.strip() for c in row[e.__name__].split("|")[3:-1]]
        for m in e:
            assert f"`{m.name}`" in cells[int(m)], (e.__name__, m.name, cells)


# -- checkpoints written with other codes ------------------------------------------------------


def _plant(folder, key, phase, status, *, fmt, table=None):
    """A chunk file as `run_chunks` writes it (one chunk of the whole sweep), in format ``fmt``."""
    n = phase.size
    meta = {
        "format": fmt,
        "key": key,
        "index": 0,
        "start": 0,
        "stop": n,
        "chunk_size": n,
        "total": n,
        "sha256": ck._checksum(phase, status),
        "seconds": 1.0,
    }
    if table is not None:
        meta["status_codes"] = table
    save_npz(
        ck.chunk_path(folder, 0), phase=phase, status=status, meta=np.asarray(json.dumps(meta))
    )


def _run(folder, legacy=ck.LEGACY_PHASE_CODES):
    calls = []
    fresh_phase = np.full(4, 1.0)
    fresh_status = np.zeros(4, np.int64)

    def compute(a, b):
        calls.append((a, b))
        return fresh_phase[a:b], fresh_status[a:b]

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        phase, status, info = ck.run_chunks(
            compute, 4, 4, key="k", checkpoint_dir=folder, progress=False,
            legacy_status_codes=legacy,
        )  # fmt: skip
    return phase, status, info, calls, [str(x.message) for x in w]


def test_old_event_chunk_is_recomputed(tmp_path):
    # An event map's chunk from before issue 29: format 2, HybridStatus codes, 6 = MAX_SEGMENTS
    # (PhaseStatus 6 is OTHER_ATTRACTOR). It must be recomputed, not read.
    phase = np.array([0.5, np.nan, 1.0, 2.0])
    status = np.array([0, 6, 0, 0], np.int64)
    _plant(str(tmp_path), "k", phase, status, fmt=2)
    ph, st, info, calls, msgs = _run(str(tmp_path), legacy=None)
    assert calls == [(0, 4)] and info["rejected"] == 1 and info["loaded"] == 0
    assert any("format 2" in m for m in msgs), msgs
    np.testing.assert_array_equal(st, 0)
    np.testing.assert_array_equal(ph, 1.0)
    # the chunk written now records its table, and a rerun reads it
    _, _, info2, calls2, _ = _run(str(tmp_path), legacy=None)
    assert calls2 == [] and info2["loaded"] == 1


def test_old_smooth_chunk_is_still_read(tmp_path):
    # A smooth map's format-2 chunk: PhaseStatus codes 0-7, whose names did not change
    phase = np.array([0.5, np.nan, 1.0, np.nan])
    status = np.array([0, 6, 0, 4], np.int64)
    _plant(str(tmp_path), "k", phase, status, fmt=2)
    ph, st, info, calls, msgs = _run(str(tmp_path))
    assert calls == [] and info["loaded"] == 1, msgs
    np.testing.assert_array_equal(st, status)
    # the table a chunk records has the printed names only (an alias is no second name)
    assert "SUCCESS" not in ck.status_table(jp.PhaseStatus)
    assert ck.status_table(jp.PhaseStatus)["CONVERGED"] == 0


def test_chunk_with_renamed_code_is_recomputed(tmp_path):
    # A format-3 chunk whose table names code 6 otherwise than PhaseStatus does now
    phase = np.array([0.5, np.nan, 1.0, 2.0])
    status = np.array([0, 6, 0, 0], np.int64)
    table = {**ck.status_table(jp.PhaseStatus), "OTHER_ATTRACTOR": 9, "MAX_SEGMENTS": 6}
    _plant(str(tmp_path), "k", phase, status, fmt=ck.FORMAT, table=table)
    _, st, info, calls, msgs = _run(str(tmp_path))
    assert calls == [(0, 4)] and info["rejected"] == 1
    assert any("code 6 as MAX_SEGMENTS where PhaseStatus 6 is OTHER_ATTRACTOR" in m for m in msgs)
    np.testing.assert_array_equal(st, 0)
    # a table that is not a {name: code} object is damage, recomputed too
    _plant(str(tmp_path), "k", phase, status, fmt=ck.FORMAT, table=["x"])
    _, _, info, calls, msgs = _run(str(tmp_path))
    assert calls == [(0, 4)] and any("status table" in m for m in msgs), msgs


def test_prc_from_adjoint_samples_statuses():
    # The shared status of the belt's and the reset models' PRC samples: a non-finite Z is
    # SOLVER_FAILED (5), a residual |Z . F - omega| / omega above norm_tol NOT_NORMALISED.
    import types

    import jax.numpy as jnp

    from jaxphase._prc.from_samples import check_num_points, prc_from_adjoint_samples

    cyc = types.SimpleNamespace(omega=jnp.asarray(2.0))
    F = jnp.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    Z = jnp.array([[2.0, 5.0], [2.0 * (1 + 1e-5), 0.0], [jnp.nan, 0.0]])
    th = jnp.array([0.0, 1.0, 2.0])
    prc = prc_from_adjoint_samples(cyc, th, Z, Z, F, norm_tol=1e-6, method="test")
    assert prc.status.tolist() == [0, 2, 5] and prc.status_enum is jp.PRCStatus
    np.testing.assert_allclose(float(prc.normalisation_error), 1e-5, rtol=1e-9)
    assert check_num_points(8.0) == 8
    for bad in (3, 4.5):
        with pytest.raises(ValueError, match="num_points must be an integer >= 4"):
            check_num_points(bad)

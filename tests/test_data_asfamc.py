"""ASF/AMC reader: Acclaim forward kinematics against a matrix implementation, missing
skeletons, malformed files (fuzzed: always an error naming file and line)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ikmo.data.asfamc import find_asf, parse_amc, parse_asf, read_amc
from ikmo.errors import DataError
from tests.fixtures_data import synth


def _acclaim_reference(asf_text: str, amc_text: str) -> dict[str, np.ndarray]:
    """Bone end points by the Acclaim spec, with explicit matrices: ``G = G_parent · C · M · C⁻¹``,
    ``end = start + G · direction · length`` (dofs compose first-listed-first)."""
    skel = parse_asf(asf_text, "ref.asf")
    frames: list[dict[str, list[float]]] = []
    for line in amc_text.splitlines():
        w = line.split()
        if not w or line.startswith((":", "#")):
            continue
        if len(w) == 1 and w[0].isdigit():
            frames.append({})
        else:
            frames[-1][w[0]] = [float(x) for x in w[1:]]
    out: dict[str, list[np.ndarray]] = {b: [] for b in skel.bones}
    out["root"] = []
    for f in frames:
        root = f["root"]
        r = Rotation.from_euler("xyz", root[3:6], degrees=True).as_matrix()
        glob = {"root": r}
        end = {"root": np.array(root[:3])}
        out["root"].append(end["root"])
        order = ["root"]
        k = 0
        while k < len(order):
            for child in skel.children.get(order[k], []):
                bone = skel.bones[child]
                c = Rotation.from_euler("xyz", bone.axis, degrees=True).as_matrix()
                vals = f.get(child, [])
                m = Rotation.from_euler("".join(d[1] for d in bone.dof), vals, degrees=True).as_matrix() if bone.dof else np.eye(3)
                glob[child] = glob[order[k]] @ c @ m @ c.T
                end[child] = end[order[k]] + glob[child] @ (bone.direction * bone.length)
                out[child].append(end[child])
                order.append(child)
            k += 1
    return {k: np.array(v) for k, v in out.items()}


def test_fk_matches_the_acclaim_definition():
    amc = synth.amc_text(6)
    clip = parse_amc(amc, parse_asf(synth.ASF_TEXT, "s.asf"), "s.amc")
    ref = _acclaim_reference(synth.ASF_TEXT, amc)
    pos = clip.global_positions()
    # A bone's joint sits where it starts: lfemur = end of lhipjoint; ltibia_end = end of ltibia.
    np.testing.assert_allclose(pos[:, clip.names.index("root")], ref["root"], atol=1e-9)
    np.testing.assert_allclose(pos[:, clip.names.index("lfemur")], ref["lhipjoint"], atol=1e-9)
    np.testing.assert_allclose(pos[:, clip.names.index("ltibia")], ref["lfemur"], atol=1e-9)
    np.testing.assert_allclose(pos[:, clip.names.index("ltibia_end")], ref["ltibia"], atol=1e-9)
    assert clip.fps == 120.0
    assert clip.metres_per_unit == pytest.approx(0.0254 / 0.45)


def test_radians_and_axis_orders():
    asf = synth.ASF_TEXT.replace("angle deg", "angle rad").replace("axis 0 0 20 XYZ", "axis 10 0 20 ZYX")
    amc_deg = synth.amc_text(3)
    rows = []
    for line in amc_deg.splitlines():
        w = line.split()
        if len(w) > 1 and w[0] in ("lfemur", "ltibia"):
            line = w[0] + " " + " ".join(f"{np.radians(float(x)):.8f}" for x in w[1:])
        elif len(w) > 1 and w[0] == "root":
            vals = [float(x) for x in w[1:]]
            line = "root " + " ".join(f"{v:.8f}" for v in vals[:3] + list(np.radians(vals[3:])))
        rows.append(line)
    rad = parse_amc("\n".join(rows), parse_asf(asf, "r.asf"), "r.amc").global_positions()
    deg = parse_amc(amc_deg, parse_asf(asf.replace("angle rad", "angle deg"), "d.asf"), "d.amc").global_positions()
    np.testing.assert_allclose(rad, deg, atol=1e-6)


def test_amc_without_its_asf(tmp_path):
    amc = synth.write(tmp_path / "07_01.amc", synth.amc_text(3))
    with pytest.raises(DataError, match=r"07_01\.amc: AMC motion without its ASF skeleton \(looked for 07\.asf"):
        read_amc(amc)
    synth.write(tmp_path / "whatever.asf", synth.ASF_TEXT)
    assert find_asf(amc).name == "whatever.asf"
    synth.write(tmp_path / "other.asf", synth.ASF_TEXT)
    with pytest.raises(DataError, match=r"2 \.asf files sit beside it"):
        find_asf(amc)
    synth.write(tmp_path / "07.asf", synth.ASF_TEXT)
    assert read_amc(amc).frames == 3


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a, m: (a.replace("lfemur ltibia", "lfemur lknee"), m), r"names bone 'lknee', which ':bonedata' does not define"),
        (lambda a, m: (a.replace("     length 7.0\n", ""), m), r"bone 'lfemur' has no 'length'"),
        (lambda a, m: (a.replace(":hierarchy", ":hierarchx"), m), r"no ':hierarchy' section"),
        (lambda a, m: (a.replace("dof rx ry rz", "dof rx ry rq"), m), r"unsupported dof 'rq'"),
        (lambda a, m: (a[: a.index("  end\n  begin\n     id 3")], m), r"lacks its 'end'|ends inside bone"),
        (lambda a, m: (a, m.replace("ltibia ", "ltibia 1 ", 1)), r"bone 'ltibia' has 2 values, the ASF declares 1"),
        (lambda a, m: (a, m.replace("ltibia ", "lknee ", 1)), r"unknown bone 'lknee'"),
        (lambda a, m: (a, re.sub(r"\nltibia [^\n]*", "", m, count=1)), r"frame 1 \(from line \d+\) lacks bone 'ltibia'"),
        (lambda a, m: (a, m.replace("\n2\n", "\n5\n")), r"frame number 5 does not follow frame 1"),
        (lambda a, m: (a, re.sub(r"(lfemur )\S+", r"\1nan", m, count=1)), r"non-finite value"),
        (lambda a, m: (a, re.sub(r"(lfemur )\S+", r"\1abc", m, count=1)), r"holds 'abc .*', not numbers"),
        (lambda a, m: (a, ""), r"no frames"),
    ],
)
def test_malformed_asf_amc_name_file_and_line(edit, message):
    asf, amc = edit(synth.ASF_TEXT, synth.amc_text(3))
    with pytest.raises(DataError, match=r"^bad\.(asf|amc):\d+: .*(" + message + ")"):
        parse_amc(amc, parse_asf(asf, "bad.asf"), "bad.amc")


_ERROR = re.compile(r"^fuzz\.(asf|amc):\d+: ")
_AMC = synth.amc_text(3)
_JUNK = st.sampled_from(["nan", "inf", "x", "begin", "end", "root", ":bonedata", ":hierarchy", "dof", "rx", "-", "", "lfemur", "9", "\x00"])


def _check(asf: str, amc: str) -> None:
    error: DataError | None = None
    try:
        clip = parse_amc(amc, parse_asf(asf, "fuzz.asf"), "fuzz.amc")
    except DataError as e:
        error = e
    if error is not None:
        assert _ERROR.match(str(error)), f"error without file and line: {error}"
        return
    assert np.all(np.isfinite(clip.global_positions()))


def _edit(data: st.DataObject, text: str) -> str:
    tokens = re.split(r"(\s+)", text)
    words = [i for i, t in enumerate(tokens) if t and not t.isspace()]
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.sampled_from(words))
        tokens[i] = data.draw(st.one_of(_JUNK, st.just(""), st.just(tokens[i] + " " + tokens[i])))
    return "".join(tokens)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_asf(data):
    _check(_edit(data, synth.ASF_TEXT), _AMC)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_amc(data):
    _check(synth.ASF_TEXT, _edit(data, _AMC))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(asf_cut=st.integers(0, len(synth.ASF_TEXT)), amc_cut=st.integers(0, len(_AMC)))
def test_fuzz_truncated(asf_cut, amc_cut):
    _check(synth.ASF_TEXT[:asf_cut], _AMC)
    _check(synth.ASF_TEXT, _AMC[:amc_cut])

"""OpenVLA's image preprocessing against TensorFlow's own output (the golden test), and the
client-side maps that go with it: the gripper, the action check, the un-normalisation key.

The golden files (``fixtures/openvla_preprocess/``, made by ``fixtures/make_openvla_golden.py``
with tensorflow-cpu in a throwaway venv) hold four real LIBERO first frames and a noise frame,
raw as robosuite renders them, and what OpenVLA's ``get_libero_image`` and centre crop make of
them. Tolerance: at most 1 grey level anywhere and a mean under 1e-4 (float32 rounding of the
Lanczos weights flips an odd pixel); the figures are printed (``pytest -s``).
"""

from pathlib import Path

import numpy as np
import pytest

from bridgelang.policies.actions import BadAction, check_action, check_chunk, openvla_gripper_to_env
from bridgelang.policies.openvla import preprocess as pp
from bridgelang.policies.openvla.local import pick_unnorm_key

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "openvla_preprocess"
MAX_DIFF, MEAN_DIFF = 1, 1e-4


@pytest.fixture(scope="module")
def golden():
    inputs, out = np.load(GOLDEN / "inputs.npz"), np.load(GOLDEN / "golden.npz")
    return inputs["raw"], list(inputs["names"]), out["resized"], out["cropped"], str(out["tensorflow"])


def _diff(a, b) -> tuple[int, float]:
    d = np.abs(a.astype(np.int64) - b.astype(np.int64))
    return int(d.max()), float(d.mean())


def test_the_client_matches_tensorflow_on_real_libero_frames(golden):
    raws, names, resized, cropped, tf_version = golden
    assert len(raws) == 5 and raws.shape[1:] == (256, 256, 3)
    worst = (0, 0.0)
    for raw, name, want_resized, want_cropped in zip(raws, names, resized, cropped):
        upright = raw[::-1, ::-1]  # what LiberoEnv observations hold
        got_resized = pp.openvla_image(upright, center_crop=False, decoder="simplejpeg")
        got_cropped = pp.openvla_image(upright, center_crop=True, decoder="simplejpeg")
        for stage, got, want in (("resized", got_resized, want_resized), ("cropped", got_cropped, want_cropped)):
            assert got.shape == want.shape == (224, 224, 3) and got.dtype == np.uint8
            mx, mean = _diff(got, want)
            print(f"{name} {stage}: max |diff| {mx}, mean {mean:.2e} (TensorFlow {tf_version})")
            assert mx <= MAX_DIFF and mean <= MEAN_DIFF, f"{name} {stage}: max {mx}, mean {mean}"
            worst = max(worst, (mx, mean))
    print(f"worst: max {worst[0]}, mean {worst[1]:.2e} over {len(raws)} frames x 2 stages")


def test_the_pil_jpeg_fallback_costs_a_few_grey_levels(golden):
    """Without simplejpeg, PIL decodes with the accurate IDCT instead of TensorFlow's fast one."""
    raws, names, _, cropped, _ = golden
    figures = [_diff(pp.openvla_image(raw[::-1, ::-1], decoder="pil"), want) for raw, want in zip(raws, cropped)]
    print("PIL fallback, cropped: " + ", ".join(f"{n} max {m} mean {a:.3f}" for n, (m, a) in zip(names, figures)))
    assert all(m <= 20 and a <= 2.0 for m, a in figures)
    assert any(m > MAX_DIFF for m, _ in figures)  # it is a fallback, not TensorFlow's result


def test_pil_lanczos_is_not_tensorflows(golden):
    """Why the resize is reimplemented: PIL's LANCZOS on the same JPEG'd frames is another
    filter (other support and weights), off by more than the tolerance."""
    from PIL import Image

    raws, names, resized, _, _ = golden
    worst = []
    for raw, want in zip(raws, resized):
        jpeg = pp.jpeg_roundtrip(np.ascontiguousarray(raw[::-1, ::-1]), decoder="simplejpeg")
        pil = np.asarray(Image.fromarray(jpeg).resize((224, 224), Image.LANCZOS))
        worst.append(_diff(pil, want))
        assert _diff(pp.lanczos3_resize(jpeg, 224), want)[0] <= MAX_DIFF
    print("PIL LANCZOS instead of TensorFlow's: " + ", ".join(f"max {m} mean {a:.3f}" for m, a in worst))
    assert max(m for m, _ in worst) > MAX_DIFF and max(a for _, a in worst) > 10 * MEAN_DIFF


def test_a_flipped_frame_does_not_pass(golden):
    raws, _, _, cropped, _ = golden
    assert _diff(pp.openvla_image(np.ascontiguousarray(raws[0])), cropped[0])[1] > 10  # not rotated: far off


def test_bad_images_are_refused_with_what_was_expected():
    with pytest.raises(ValueError, match=r"HxWx3 uint8 image, got shape \(4, 4\)"):
        pp.openvla_image(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="dtype float32"):
        pp.openvla_image(np.zeros((256, 256, 3), np.float32))


@pytest.mark.parametrize("model, env", [(1.0, -1.0), (0.0, 1.0), (0.9, -1.0), (0.2, 1.0), (0.5, 0.0)])
def test_openvla_gripper_map(model, env):
    """[0,1] -> [-1,1], sign, inverted: the model's 1 (open, RLDS) is robosuite's -1 (open)."""
    out = openvla_gripper_to_env(np.array([0.1, 0, 0, 0, 0, 0, model]))
    assert out[-1] == env and out[0] == 0.1


@pytest.mark.parametrize("answer, reason", [
    ("error", "answered 'error' instead of an action"),
    ([0.0] * 6, r"shape \(6,\), expected \(7,\)"),
    ([[0.0] * 7], r"shape \(1, 7\)"),
    ([0, 0, 0, float("nan"), 0, 0, 1], "non-finite"),
    ({"a": 1}, "expected 7 numbers"),
])
def test_every_answer_is_checked(answer, reason):
    with pytest.raises(BadAction, match=reason):
        check_action(answer, "server X")


def test_chunks_are_checked():
    assert check_chunk(np.zeros((10, 7)), "s", 5).shape == (10, 7)
    with pytest.raises(BadAction, match="fewer than the 5 steps"):
        check_chunk(np.zeros((3, 7)), "s", 5)
    with pytest.raises(BadAction, match=r"shape \(10, 6\)"):
        check_chunk(np.zeros((10, 6)), "s", 5)


def test_unnorm_key_follows_openvlas_rule():
    assert pick_unnorm_key({"libero_goal": {}}, "libero_goal") == "libero_goal"
    assert pick_unnorm_key({"libero_goal_no_noops": {}, "libero_10_no_noops": {}}, "libero_goal") == "libero_goal_no_noops"
    # a LIBERO-PRO suite takes the key of the suite it perturbs
    assert pick_unnorm_key({"libero_goal_no_noops": {}, "x": {}}, "libero_goal_lan") == "libero_goal_no_noops"
    with pytest.raises(ValueError, match="'libero_object' not in the checkpoint's norm_stats"):
        pick_unnorm_key({"libero_goal": {}, "x": {}}, "libero_object")

"""Learned motion models: shapes, the bilinear discretisation, keyframe interpolation, gradients,
padding consistency, execution paths, the registry and weights-file checks."""
import math
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dmtrack.motion import history as H  # noqa: E402
from dmtrack.motion.deform_mamba import DeformConfig, DeformMamba, interpolate_keyframes  # noqa: E402
from dmtrack.motion.learned import LearnedMotion  # noqa: E402
from dmtrack.motion.mamba import MambaBlock, MambaConfig, MambaEncoder, bilinear_discretize  # noqa: E402
from dmtrack.motion.net import FusedNet, MotionNet, MotionNetConfig  # noqa: E402
from dmtrack.motion.normalize import denormalize, normalize  # noqa: E402
from dmtrack.motion.registry import make_motion_model  # noqa: E402
from dmtrack.motion.weights_file import WeightsError, load_weights, save_weights  # noqa: E402


def _inputs(b=5, T=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    since = torch.randint(1, 12, (b,), generator=g).float()
    missing = torch.from_numpy(H.missing_mask(since.numpy(), T))
    return (torch.randn(b, T, 8, generator=g), torch.randn(b, 8, generator=g), torch.randn(b, 8, generator=g),
            torch.rand(b, 8, generator=g) + 0.01, missing, since)


@pytest.mark.parametrize("predictor", ["deform", "mamba", "lstm"])
@pytest.mark.parametrize("fusion", ["none", "average", "gate"])
@pytest.mark.parametrize("conditioned", [False, True])
def test_shapes(predictor, fusion, conditioned):
    net = MotionNet(MotionNetConfig(predictor=predictor, conditioned=conditioned))
    x_mam, alpha, sigma_mam = net(*_inputs())
    assert x_mam.shape == alpha.shape == sigma_mam.shape == (5, 8)
    assert (alpha > 0).all() and (alpha < 1).all() and (sigma_mam > 0).all()
    state, sigma = FusedNet(net, fusion)(*_inputs())
    assert state.shape == sigma.shape == (5, 8)


def test_encoder_shapes_and_causality():
    cfg = MambaConfig(d_model=16, n_layers=2, d_state=4)
    enc = MambaEncoder(cfg)
    z = torch.randn(3, 6, 16)
    out = enc(z)
    assert out.shape == (3, 6, 16)
    z2 = z.clone()
    z2[:, 4:] += 1.0  # a change in the future must not affect the past
    assert torch.allclose(enc(z2)[:, :4], out[:, :4], atol=1e-6)


def test_bilinear_scalar_by_hand():
    delta, A, B = torch.tensor([[0.1]]), torch.tensor([[-2.0]]), torch.tensor([[3.0]])
    dA, dB = bilinear_discretize(delta, A, B)
    # Ā = (1 + ΔA/2)/(1 - ΔA/2) = 0.9/1.1,  B̄ = ΔB/(1 - ΔA/2) = 0.3/1.1
    assert dA.item() == pytest.approx(0.9 / 1.1, abs=1e-7)
    assert dB.item() == pytest.approx(0.3 / 1.1, abs=1e-7)


def test_scan_matches_hand_computed_recurrence():
    blk = MambaBlock(MambaConfig(d_model=1, n_layers=1, d_state=1, expand=1, d_conv=1))
    with torch.no_grad():
        blk.A_log.fill_(math.log(2.0))  # A = -2
        blk.D.fill_(0.5)
    u = torch.tensor([[[1.0], [2.0]]])  # (b=1, l=2, e=1)
    delta = torch.tensor([[[0.1], [0.3]]])
    B = torch.tensor([[[3.0], [1.0]]])
    C = torch.tensor([[[2.0], [-1.0]]])
    y = blk.selective_scan(u, delta, B, C)
    a1, b1 = 0.9 / 1.1, 0.3 / 1.1  # step 1: Δ = 0.1, B = 3
    a2, b2 = (1 - 0.3) / (1 + 0.3), 0.3 * 1.0 / (1 + 0.3)  # step 2: Δ = 0.3, B = 1
    h1 = b1 * 1.0
    h2 = a2 * h1 + b2 * 2.0
    assert y[0, 0, 0].item() == pytest.approx(2.0 * h1 + 0.5 * 1.0, abs=1e-6)
    assert y[0, 1, 0].item() == pytest.approx(-1.0 * h2 + 0.5 * 2.0, abs=1e-6)
    assert a1 == pytest.approx(bilinear_discretize(torch.tensor(0.1), torch.tensor(-2.0), torch.tensor(1.0))[0].item())


def test_keyframe_interpolation_by_hand():
    t = torch.arange(8.0)[:, None]
    X = (10 * t + torch.arange(8.0)[None, :])[None]  # X[t, j] = 10 t + j   (1, 8, 8)
    o = torch.tensor([[0.5, 2.25, 6.9, 7.0]])
    out = interpolate_keyframes(X, o)
    expected = torch.tensor([5.0, 22.5, 69.0, 70.0])[:, None] + torch.arange(8.0)[None]
    assert torch.allclose(out[0], expected, atol=1e-5)
    # the paper's formula with floor/ceil, for a non-integer offset
    o_i, a = 2.25, 0.25
    assert torch.allclose(out[0, 1], (1 - a) * X[0, math.floor(o_i)] + a * X[0, math.ceil(o_i)])


def test_gradients_reach_the_offsets():
    torch.manual_seed(0)
    m = DeformMamba(MambaConfig(d_model=16, n_layers=1), DeformConfig())
    torch.nn.init.normal_(m.head.proj.weight)  # the head is zero-initialised
    x = torch.randn(4, 8, 8)
    m(x).pow(2).sum().backward()
    for p in m.offsets.parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0


def test_padding_matches_window_from_boxes():
    rng = np.random.default_rng(0)
    boxes = rng.uniform(10, 100, size=(11, 4))
    T = 8
    hist, lengths = None, None
    for k in range(len(boxes)):
        if hist is None:
            e = H.new_entry(boxes[:1], None)
            hist, lengths = H.init_histories(e, T), np.ones(1, dtype=int)
        else:
            hist, lengths = H.push(hist, lengths, H.new_entry(boxes[k : k + 1], hist[:, -1]))
        ref, n = H.window_from_boxes(boxes[: k + 1], T)
        np.testing.assert_allclose(hist[0], ref, atol=1e-12)
        assert lengths[0] == n


def test_training_windows_use_the_tracker_history_rule():
    from dmtrack.train.synthetic import synthetic_tracks
    from dmtrack.train.windows import AugmentConfig, build_windows

    tr = synthetic_tracks(1, 20, seed=3)[0]
    ws = build_windows([tr], 8, AugmentConfig(pos_noise=(0, 0), size_noise=(0, 0), miss_prob=0, gap_prob=0))
    for t in (1, 3, 12):  # window k predicts frame k + 1 from frames 0..k
        ref, _ = H.window_from_boxes(tr[:t], 8)
        nz = normalize(ref[None], ref[None, -1], np.ones((1, 8)))
        np.testing.assert_allclose(ws.history[t - 1], nz.history[0], atol=1e-4)


def test_missing_mask_flags_the_coasted_entries():
    m = H.missing_mask(np.array([1, 2, 4, 30]), 8)
    np.testing.assert_array_equal(m[0], np.zeros(8))  # matched in the previous frame: nothing coasted
    np.testing.assert_array_equal(m[1], [0, 0, 0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(m[2], [0, 0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(m[3], np.ones(8))  # lost longer than the history


def test_offsets_can_reach_the_newest_entry():
    """OffsetNet saturates at T - 1 for a finite MLP output (issue 16: a bare sigmoid never got there)."""
    from dmtrack.motion.deform_mamba import OffsetNet

    off = OffsetNet(DeformConfig())
    with torch.no_grad():
        off.mlp[2].bias.fill_(4.0)  # sigmoid(4) = 0.982 < 1: short of T - 1 without the margin
        off.mlp[2].weight.zero_()
    o = off(torch.zeros(2, 8, 8))
    assert torch.allclose(o, torch.full((2, 4), 7.0))


def test_normalize_roundtrip_and_cv_guess():
    rng = np.random.default_rng(1)
    hist = rng.uniform(20, 200, size=(6, 8, 8))
    nz = normalize(hist, hist[:, -1], np.ones((6, 8)))
    state, _ = denormalize(nz.cv, nz.kalman_sigma, nz.offset, nz.scale)
    last = hist[:, -1]
    np.testing.assert_allclose(state[:, :4], last[:, :4] + last[:, 4:], rtol=1e-5)


@pytest.mark.parametrize("backend", ["jit", "onnx"])
@pytest.mark.parametrize("conditioned", [False, True])
def test_execution_paths_agree_with_eager(backend, conditioned):
    """The exported paths (TorchScript trace + freeze, ONNX Runtime) against eager PyTorch, the
    reference, for lost ages k = 1 … 20 in one batch."""
    if backend == "onnx":
        pytest.importorskip("onnxruntime")
    torch.manual_seed(0)
    net = MotionNet(MotionNetConfig(conditioned=conditioned))
    torch.nn.init.normal_(net.predictor.head.proj.weight, std=0.1)
    rng = np.random.default_rng(0)
    hist = rng.uniform(50, 150, size=(7, 8, 8))
    hist[:, :, 4:] = rng.normal(0, 2, size=(7, 8, 4))
    kal, sig = hist[:, -1] + 1.0, np.full((7, 8), 3.0)
    since = np.array([1, 2, 3, 5, 8, 13, 20])
    eager = LearnedMotion(net, "gate", backend="eager", threads=None)
    ref = eager.predict(hist, np.full(7, 8), kal, sig, since)
    if conditioned:  # the horizon reaches the output (else this test could not tell k apart)
        assert np.abs(eager.predict(hist, np.full(7, 8), kal, sig)[0] - ref[0]).max() > 1e-3
    other = LearnedMotion(net, "gate", backend=backend, threads=None)
    assert other.backend == backend
    for n in (7, 2):  # a batch size other than the traced one
        got = other.predict(hist[:n], np.full(n, 8), kal[:n], sig[:n], since[:n])
        np.testing.assert_allclose(got[0], ref[0][:n], rtol=1e-4, atol=1e-3)
        np.testing.assert_allclose(got[1], ref[1][:n], rtol=1e-4, atol=1e-3)
    empty = other.predict(np.zeros((0, 8, 8)), np.zeros(0), np.zeros((0, 8)), np.zeros((0, 8)))
    assert empty[0].shape == (0, 8)


def test_registry_names_and_kalman(tmp_path):
    with pytest.raises(ValueError, match="valid: kalman, lstm, mamba, deform"):
        make_motion_model("transformer", "gate", None)
    with pytest.raises(ValueError, match="valid: none, average, gate"):
        make_motion_model("deform", "max", None)
    m = make_motion_model("kalman", "gate", None)
    s, sg = m.predict(np.zeros((2, 8, 8)), np.ones(2), np.ones((2, 8)), np.full((2, 8), 2.0))
    assert (s == 1).all() and (sg == 2).all()
    w = tmp_path / "w.pt"
    save_weights(w, MotionNet(MotionNetConfig(predictor="mamba")))
    m = make_motion_model("mamba", "average", str(w), backend="eager", threads=None)
    assert m.predict(np.ones((3, 8, 8)), np.ones(3), np.ones((3, 8)), np.ones((3, 8)))[0].shape == (3, 8)


def test_mismatched_weights_give_clear_errors(tmp_path):
    w = tmp_path / "w.pt"
    save_weights(w, MotionNet(MotionNetConfig(predictor="deform")))
    with pytest.raises(WeightsError, match="holds a 'deform' predictor, but motion 'lstm'"):
        load_weights(w, predictor="lstm")
    with pytest.raises(WeightsError, match="history_length 8, but history_length 6"):
        make_motion_model("deform", "gate", str(w), history_length=6)
    blob = torch.load(str(w), weights_only=True)
    blob["state_dict"]["predictor.head.proj.weight"] = torch.zeros(8, 99)
    torch.save(blob, str(w))
    with pytest.raises(WeightsError, match=r"predictor.head.proj.weight: file \(8, 99\) vs model \(8, 32\)"):
        load_weights(w)
    blob["format_version"] = 99
    torch.save(blob, str(w))
    with pytest.raises(WeightsError, match="format_version 99"):
        load_weights(w)
    (tmp_path / "junk.pt").write_text("not weights")
    with pytest.raises(WeightsError, match="not a readable motion weights file"):
        load_weights(tmp_path / "junk.pt")
    with pytest.raises(WeightsError, match="not found"):
        load_weights(tmp_path / "missing.pt")


def test_import_dmtrack_does_not_import_torch():
    code = "import sys, dmtrack, dmtrack.motion; dmtrack.motion.make_motion_model('kalman', 'none', None); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

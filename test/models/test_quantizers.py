"""Known-answer tests of the quantizers: forward values and gradients worked out by hand
from the formulas in quant.md (the arithmetic is in the comments)."""

import math

import pytest
import torch

from eva_ros.errors import ConfigError
from eva_ros.models.compress import quantizers as q


def t(values):
    return torch.tensor(values, dtype=torch.float32)


def leaf(values):
    return t(values).requires_grad_(True)


def close(a, b, atol=1e-6):
    assert torch.allclose(torch.as_tensor(a, dtype=torch.float32), t(b), atol=atol), (a, b)


# --------------------------------------------------------------------------------- LSQ+
def test_lsq_plus_function_values_and_gradients():
    # 2-bit asymmetric activations: n = 0, p = 3; s = 0.5, beta = -0.25, g = 0.5.
    # z = (x + 0.25) / 0.5 = [-1.5, 0.1, 1.1, 2.3, 4.5]: below, in, in, in, above.
    x = leaf([-1.0, -0.2, 0.3, 0.9, 2.0])
    s, beta = leaf(0.5), leaf(-0.25)
    out = q.LsqPlusFunction.apply(x, s, beta, 0, 3, 0.5)
    # round(clamp(z)) = [0, 0, 1, 2, 3] -> * 0.5 - 0.25
    close(out, [-0.25, -0.25, 0.25, 0.75, 1.25])
    out.backward(t([1.0, 2.0, 3.0, 4.0, 5.0]))
    close(x.grad, [0.0, 2.0, 3.0, 4.0, 0.0])  # 1 inside, 0 outside
    # d/ds = n | round(z) - z | p = [0, -0.1, -0.1, -0.3, 3]; weighted: -0.2 - 0.3 - 1.2 + 15
    close(s.grad, 13.3 * 0.5, atol=1e-5)
    # d/dbeta = 1 outside: 1 + 5
    close(beta.grad, 6.0 * 0.5)


def test_lsq_plus_function_without_offset():
    # 3-bit signed weights: n = -4, p = 3, s = 0.5, no beta: z = [-5, -1.2, 0.7, 1.6]
    w, s = leaf([-2.5, -0.6, 0.35, 0.8]), leaf(0.5)
    out = q.LsqPlusFunction.apply(w, s, None, -4, 3, 1.0)
    close(out, [-2.0, -0.5, 0.5, 1.0])
    out.sum().backward()
    close(w.grad, [0.0, 1.0, 1.0, 1.0])
    # -4 + (-1 + 1.2) + (1 - 0.7) + (2 - 1.6) = -4 + 0.2 + 0.3 + 0.4
    close(s.grad, -3.1, atol=1e-5)


def test_lsq_plus_weight_init_and_gradient_scale():
    # mu = 0.1, unbiased sigma = sqrt(0.26 / 3) = 0.294392; 3 bits: 2^(b-1) = 4
    # s = max(|0.1 - 0.883176|, |0.1 + 0.883176|) / 4 = 0.983176 / 4 = 0.245794
    quant = q.LsqPlusQuantizer(3, 'weight')
    w = leaf([-0.2, 0.0, 0.1, 0.5])
    out = quant(w)
    close(quant.s.detach(), 0.2457940, atol=1e-6)
    # z = w / s = [-0.813689, 0, 0.406845, 2.034224] -> [-1, 0, 0, 2] * s
    close(out, [-0.2457940, 0.0, 0.0, 0.4915880])
    out.sum().backward()
    # g = 1 / sqrt(N Q_P) = 1 / sqrt(4 * 3); sum(round(z) - z) = -0.627379
    # learnt as log_s: d/dlog_s = s d/ds
    close(quant.log_s.grad, 0.2457940 * -0.627379 / math.sqrt(12), atol=1e-6)
    assert int(quant.init_count) == 1
    quant(w * 10)  # initialised once: a later forward keeps s
    close(quant.s.detach(), 0.2457940, atol=1e-6)


def test_lsq_plus_activation_init_from_first_batches():
    quant = q.LsqPlusQuantizer(2, 'activation', init_batches=2).train()
    x = leaf([[-1.0, -0.2, 0.3, 0.9, 2.0]])  # one sample of 5 features
    # min -1, max 2: s = 3 / (3 - 0) = 1, beta = min - n s = -1
    out = quant(x)
    close(quant.s.detach(), 1.0)
    close(quant.beta.detach(), -1.0)
    # z = x + 1 = [0, 0.8, 1.3, 1.9, 3] -> [0, 1, 1, 2, 3] - 1
    close(out, [[-1.0, 0.0, 0.0, 1.0, 2.0]])
    out.backward(t([[1.0, 2.0, 3.0, 4.0, 5.0]]))
    # all inside: d/ds = 0 + 0.2 * 2 - 0.3 * 3 + 0.1 * 4 + 0 = -0.1; g = 1 / sqrt(5 * 3)
    close(quant.log_s.grad, 1.0 * -0.1 / math.sqrt(15), atol=1e-6)  # s = 1
    close(quant.beta.grad, 0.0)
    # second batch widens the running range to [-3, 2]: s = 5 / 3, beta = -3
    quant(t([[-3.0, 0.0, 0.0, 0.0, 0.0]]))
    close(quant.s.detach(), 5 / 3)
    close(quant.beta.detach(), -3.0)
    quant(t([[-30.0, 0.0, 0.0, 0.0, 90.0]]))  # init is over after init_batches
    close(quant.s.detach(), 5 / 3)


def test_lsq_plus_errors():
    with pytest.raises(ConfigError, match=r'LSQ\+ needs 2 to 8 bits, got 1'):
        q.LsqPlusQuantizer(1, 'weight')
    with pytest.raises(ConfigError, match=r"LSQ\+ kind must be 'weight' or 'activation', got 'w'"):
        q.LsqPlusQuantizer(4, 'w')


# ------------------------------------------------------------------------------- DoReFa
def test_dorefa_quantize_k():
    # k = 2: round(3 r) / 3 for r = [0, 0.2, 0.4, 0.9, 1] -> [0, 1, 1, 3, 3] / 3
    r = leaf([0.0, 0.2, 0.4, 0.9, 1.0])
    out = q.quantize_k(r, 2)
    close(out, [0.0, 1 / 3, 1 / 3, 1.0, 1.0])
    out.sum().backward()
    close(r.grad, [1.0] * 5)  # straight through


def test_dorefa_activation_values_and_gradient():
    a = leaf([-0.5, 0.2, 0.4, 0.9, 1.7])
    out = q.DoReFaActivation(2)(a)  # clip to [0, 1], then quantize_2
    close(out, [0.0, 1 / 3, 1 / 3, 1.0, 1.0])
    out.sum().backward()
    close(a.grad, [0.0, 1.0, 1.0, 1.0, 0.0])
    close(q.DoReFaActivation(1)(t([-0.3, 0.4, 0.6, 1.2])), [0.0, 0.0, 1.0, 1.0])


def test_dorefa_weights():
    # k = 1: sign(w) * mean|w|, mean|w| = (0.5 + 0.25 + 1 + 2) / 4 = 0.9375; identity grad
    w = leaf([[0.5, -0.25], [1.0, -2.0]])
    out = q.DoReFaWeight(1)(w)
    close(out, [[0.9375, -0.9375], [0.9375, -0.9375]])
    out.backward(t([[1.0, 2.0], [3.0, 4.0]]))
    close(w.grad, [[1.0, 2.0], [3.0, 4.0]])
    # k = 2: x = tanh(w) / (2 tanh(2)) + 1/2 = [0.551694, 0.739680, 0.104994, 1];
    # round(3 x) = [2, 2, 0, 3] -> 2 * [2, 2, 0, 3] / 3 - 1
    close(q.DoReFaWeight(2)(t([0.1, 0.5, -1.0, 2.0])), [1 / 3, 1 / 3, -1.0, 1.0])


def test_dorefa_errors():
    with pytest.raises(ConfigError, match='DoReFa needs 1 to 8 bits, got 9'):
        q.DoReFaWeight(9)
    with pytest.raises(ConfigError, match='DoReFa needs 1 to 8 bits, got 0'):
        q.DoReFaActivation(0)


# ------------------------------------------------------------------------------- IR-Net
@pytest.mark.parametrize(('epoch', 'epochs', 't_want', 'k_want'), [
    (0, 10, 1e-3, 1000.0),  # t = T_min
    (5, 10, 0.1, 10.0),  # 1e-3 * 10^(0.5 * log10(1e4)) = 1e-3 * 100
    (2, 8, 0.01, 100.0),  # 1e-3 * 10^(0.25 * 4)
    (10, 10, 10.0, 1.0),  # t = T_max, k = max(1 / 10, 1)
])
def test_ede_schedule(epoch, epochs, t_want, k_want):
    tt, k = q.ede_schedule(epoch, epochs)
    assert tt == pytest.approx(t_want, rel=1e-9)
    assert k == pytest.approx(k_want, rel=1e-9)


def test_ede_schedule_errors():
    with pytest.raises(ConfigError, match='epoch=11, epochs=10'):
        q.ede_schedule(11, 10)
    with pytest.raises(ConfigError, match='epoch=0, epochs=0'):
        q.ede_schedule(0, 0)


def test_ede_sign_gradient_at_epoch():
    act = q.EdeSign()
    act.set_epoch(5, 10)  # t = 0.1, k = 10: grad = k t (1 - tanh^2(t x)) = 1 - tanh^2(0.1 x)
    x = leaf([0.0, 5.0, -10.0])
    out = act(x)
    close(out, [1.0, 1.0, -1.0])  # sign(0) = +1
    out.sum().backward()
    # 1 - tanh^2(0) = 1; 1 - tanh^2(0.5) = 0.786448; 1 - tanh^2(-1) = 0.419974
    close(x.grad, [1.0, 0.786448, 0.419974])
    act.set_epoch(10, 10)  # t = 10, k = 1: grad = 10 (1 - tanh^2(10 x))
    x = leaf([0.0, 0.05])
    act(x).sum().backward()
    close(x.grad, [10.0, 7.864477], atol=1e-5)


def test_irnet_weights_libra_pb():
    w = t([[1.0, 2.0, 3.0, 6.0], [-4.0, 0.0, 0.0, 4.0]])
    # row 0: W - 3 = [-2, -1, 0, 3], unbiased std sqrt(14 / 3) = 2.160247
    #   W_hat = [-0.925820, -0.462910, 0, 1.388730], mean|W_hat| = 0.694365,
    #   log2 = -0.526 -> 2^-1; sign (0 -> +1) = [-1, -1, 1, 1]
    # row 1: mean 0, std sqrt(32 / 3); W_hat = [-1.224745, 0, 0, 1.224745],
    #   mean|W_hat| = 0.612372, log2 = -0.708 -> 2^-1
    close(q.IrNetWeight(standardise=True)(w), [[-0.5, -0.5, 0.5, 0.5], [-0.5, 0.5, 0.5, 0.5]])
    # IRNet*: no divide-by-std. row 0: mean|W - mean| = 1.5 -> 2^round(0.585) = 2;
    # row 1: mean|W| = 2 -> 2^1
    close(q.IrNetWeight(standardise=False)(w), [[-2.0, -2.0, 2.0, 2.0], [-2.0, 2.0, 2.0, 2.0]])


def test_irnet_star_weight_gradient_through_ede():
    quant = q.IrNetWeight(standardise=False)
    quant.set_epoch(1, 1)  # t = 10, k = 1
    w = leaf([[1.0, 2.0, 3.0, 6.0]])
    quant(w).sum().backward()
    # W_hat = W - 3 = [-2, -1, 0, 3]; EDE' = 10 (1 - tanh^2(10 W_hat)) = [~0, ~0, 10, ~0];
    # times the detached scale 2: [0, 0, 20, 0]; through W - mean(W): g - mean(g)
    close(w.grad, [[-5.0, -5.0, 15.0, -5.0]], atol=1e-5)


def test_set_epoch_reaches_every_ede_module():
    model = torch.nn.Sequential(q.EdeSign(), q.IrNetWeight(), torch.nn.ReLU())
    assert q.set_epoch(model, 5, 10) == 2
    assert model[0].t == pytest.approx(0.1)
    assert model[1].k == pytest.approx(10.0)


# ----------------------------------------------------------------------------- ReActNet
def test_approx_sign():
    x = leaf([-1.5, -0.5, 0.0, 0.25, 0.99, 1.0])
    out = q.ApproxSignFunction.apply(x)
    close(out, [-1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
    out.sum().backward()
    # 0 | 2 + 2(-0.5) | 2 - 0 | 2 - 0.5 | 2 - 1.98 | 0 (x = 1 is outside [0, 1))
    close(x.grad, [0.0, 1.0, 2.0, 1.5, 0.02, 0.0], atol=1e-5)


def test_rsign_learnable_threshold():
    rsign = q.RSign(2)
    with torch.no_grad():
        rsign.alpha.copy_(t([0.5, -0.5]))
    x = leaf([[[[0.25, 1.0]], [[-1.0, 0.0]]]])  # (1, 2, 1, 2)
    out = rsign(x)
    # u = x - alpha: channel 0 [-0.25, 0.5], channel 1 [-0.5, 0.5]
    close(out, [[[[-1.0, 1.0]], [[-1.0, 1.0]]]])
    out.sum().backward()
    # ApproxSign'(u): [2 - 0.5, 2 - 1], [2 - 1, 2 - 1]; d/dalpha = -sum per channel
    close(x.grad, [[[[1.5, 1.0]], [[1.0, 1.0]]]])
    close(rsign.alpha.grad, [-2.5, -2.0])


def test_rprelu_values_and_gradients():
    act = q.RPReLU(2)
    with torch.no_grad():
        act.gamma.copy_(t([0.5, -1.0]))
        act.beta.copy_(t([0.1, 0.25]))
        act.zeta.copy_(t([1.0, 0.0]))
    x = leaf([[[1.0, 0.0], [0.0, -3.0]]])  # (1, 2, 2): channel on dim 1
    out = act(x)
    # ch 0: u = x - 0.5 = [0.5, -0.5] -> [0.5 + 1, 0.1 * -0.5 + 1]
    # ch 1: u = x + 1 = [1, -2] -> [1 + 0, 0.25 * -2 + 0]
    close(out, [[[1.5, 0.95], [1.0, -0.5]]])
    out.sum().backward()
    close(x.grad, [[[1.0, 0.1], [1.0, 0.25]]])
    close(act.gamma.grad, [-1.1, -1.25])  # -(d/dx) summed
    close(act.beta.grad, [-0.5, -2.0])  # u where u <= 0
    close(act.zeta.grad, [2.0, 2.0])
    close(q.RPReLU(3, slope=0.1015625).beta.detach(), [0.1015625] * 3)


def test_reactnet_weights():
    w = leaf([[0.5, -2.0], [0.1, 0.3]])
    out = q.ReActWeight()(w)
    # per output channel mean|W|: (0.5 + 2) / 2 = 1.25, (0.1 + 0.3) / 2 = 0.2
    close(out, [[1.25, -1.25], [0.2, 0.2]])
    out.backward(t([[1.0, 2.0], [3.0, 4.0]]))
    close(w.grad, [[1.0, 0.0], [3.0, 4.0]])  # straight through clamp(W, -1, 1)


def test_distillation_loss_is_mse_to_detached_teacher():
    student, teacher = leaf([[1.0, 2.0, 3.0]]), leaf([[0.0, 2.0, 5.0]])
    loss = q.distillation_loss(student, teacher)
    assert float(loss.detach()) == pytest.approx((1 + 0 + 4) / 3)
    loss.backward()
    close(student.grad, [[2 / 3, 0.0, -4 / 3]])  # 2 (s - t) / 3
    assert teacher.grad is None

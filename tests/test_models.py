"""The three agents: output shapes, the recurrent state across resets, weights handling."""

import pytest
import torch

from objnav_data.errors import ObjnavError
from objnav_train.models import ModelConfig, make_agent


def obs(t, n, size, depth=False):
    o = {"rgb": torch.randint(0, 255, (t, n, size, size, 3), dtype=torch.uint8),
         "goal": torch.randint(0, 12, (t, n))}
    if depth:
        o["depth"] = torch.rand(t, n, size, size, 1) * 5
    return o


@pytest.mark.parametrize("name,size,depth,precision", [("cnn", 64, False, "float32"),
                                                       ("rgb-resnet18", 224, False, "float32"),
                                                       ("rgbd-resnet18", 224, True, "float32"),
                                                       ("rgbd-resnet18", 224, True, "bfloat16")])
def test_output_shapes(name, size, depth, precision):
    torch.manual_seed(0)
    agent = make_agent(ModelConfig(name=name, encoder_weights="random", precision=precision), value_heads=2)
    logits, values, h = agent(obs(2, 1, size, depth), agent.initial_hidden(1), torch.zeros(2, 1))
    assert logits.shape == (2, 1, 6) and values.shape == (2, 1, 2) and h.shape == (1, 1, 512)
    assert logits.dtype == values.dtype == h.dtype == torch.float32
    if name != "cnn":
        assert agent.embed({k: v[0] for k, v in obs(2, 1, size, depth).items()}).shape == (1, 1568)
        assert all(not p.requires_grad for p in agent.encoder.parameters())  # the ResNet18 is frozen
        assert agent.features(obs(1, 1, size)["rgb"][0]).shape == (1, 512, 7, 7)


def test_sequence_forward_equals_stepwise_with_resets():
    """The GRU state at each step of a sequence equals the one the agent had when acting."""
    torch.manual_seed(0)
    agent = make_agent(ModelConfig(name="cnn"))
    T, N = 10, 3
    o = obs(T, N, 48)
    starts = torch.zeros(T, N)
    starts[4, 0] = starts[7, 2] = starts[2, 1] = 1.0
    h = agent.initial_hidden(N)
    step_logits, recorded = [], []
    with torch.no_grad():
        for t in range(T):
            h = h * (1 - starts[t]).view(1, N, 1)
            recorded.append(h[0].clone())
            lg, _, h = agent({k: v[t:t + 1] for k, v in o.items()}, h, torch.zeros(1, N))
            step_logits.append(lg[0])
        # a sequence from step 3, from the hidden state recorded there
        lg, _, _ = agent({k: v[3:] for k, v in o.items()}, recorded[3][None], starts[3:] * (torch.arange(T - 3) > 0)
                         .float().view(-1, 1))
    assert torch.allclose(lg, torch.stack(step_logits[3:]), atol=1e-6)


def test_segment_gru_matches_step_by_step_with_gradients():
    """Many resets (several per column, at t=0 too) from a non-zero carried state: outputs, the last
    state and the gradients equal a step-by-step loop that zeroes the state at each start."""
    torch.manual_seed(1)
    agent = make_agent(ModelConfig(name="cnn"))
    T, N = 12, 4
    o = obs(T, N, 32)
    starts = (torch.rand(T, N) < 0.3).float()
    starts[0, 1] = 1.0
    starts[:, 3] = 0.0  # one column without a reset
    h0 = torch.randn(1, N, agent.cfg.hidden)

    def grads(loss):
        agent.zero_grad()
        loss.backward()
        return [p.grad.clone() for p in agent.gru.parameters()]

    lg, v, h_last = agent(o, h0, starts)
    g_seq = grads(lg.square().sum() + v.sum())
    h, step_lg, step_v = h0, [], []
    for t in range(T):
        lg_t, v_t, h = agent({k: x[t:t + 1] for k, x in o.items()}, h * (1 - starts[t]).view(1, N, 1),
                             torch.zeros(1, N))
        step_lg.append(lg_t[0])
        step_v.append(v_t[0])
    step_lg, step_v = torch.stack(step_lg), torch.stack(step_v)
    g_step = grads(step_lg.square().sum() + step_v.sum())
    assert torch.allclose(lg, step_lg, atol=1e-5) and torch.allclose(v, step_v, atol=1e-5)
    assert torch.allclose(h_last, h, atol=1e-5)
    assert all(torch.allclose(a, b, atol=1e-4, rtol=1e-4) for a, b in zip(g_seq, g_step))


def test_missing_imagenet_weights_fail_clearly(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(ObjnavError, match="--encoder-weights"):
        make_agent(ModelConfig(name="rgb-resnet18", encoder_weights="imagenet"))
    with pytest.raises(ObjnavError, match="no such file"):
        make_agent(ModelConfig(name="rgb-resnet18", encoder_weights=str(tmp_path / "nope.pth")))


def test_weights_from_a_file(tmp_path):
    import torchvision

    net = torchvision.models.resnet18(weights=None)
    torch.save(net.state_dict(), tmp_path / "r18.pth")
    agent = make_agent(ModelConfig(name="rgb-resnet18", encoder_weights=str(tmp_path / "r18.pth")))
    assert torch.equal(agent.encoder[0].weight, net.conv1.weight)


@pytest.mark.parametrize("n_actions", [4, 6])
def test_initial_stop_probability(n_actions):
    """The initial policy stops with the asked probability and spreads the rest evenly."""
    torch.manual_seed(0)
    agent = make_agent(ModelConfig(name="cnn", initial_stop_prob=0.05), n_actions)
    with torch.no_grad():
        logits, _, _ = agent(obs(3, 2, 32), agent.initial_hidden(2), torch.zeros(3, 2))
    probs = torch.softmax(logits, -1)
    assert torch.allclose(probs[..., -1], torch.full((3, 2), 0.05), atol=0.01)
    assert torch.allclose(probs[..., :-1], torch.full((3, 2, n_actions - 1), 0.95 / (n_actions - 1)), atol=0.02)
    with pytest.raises(ObjnavError, match="initial_stop_prob"):
        make_agent(ModelConfig(name="cnn", initial_stop_prob=1.0))


def test_cnn_sizes_are_configurable_and_default_to_the_study_agent(tmp_path):
    """`cnn_widths` and `cnn_channels` size the cnn (from YAML as lists); the defaults build the agent
    the committed checkpoints hold, and a config without the keys loads as that agent."""
    from objnav_data.typed_config import ConfigError, from_dict, to_dict
    from objnav_train.models import agent_from_meta, agent_meta, model_config

    default = make_agent(model_config("cnn"), n_actions=4)
    shapes = {k: tuple(v.shape) for k, v in default.state_dict().items()}
    assert shapes["encoder.net.0.weight"] == (16, 3, 8, 8) and shapes["gru.weight_ih_l0"] == (3 * 128, 32 * 49)
    old_meta = agent_meta(default)
    for key in ("cnn_widths", "cnn_channels"):  # a checkpoint written before these keys existed
        del old_meta["config"][key]
    assert {k: tuple(v.shape) for k, v in agent_from_meta(old_meta).state_dict().items()} == shapes

    cfg = from_dict(ModelConfig, {"name": "cnn", "cnn_widths": [8, 16, 24], "cnn_channels": 16})
    small = make_agent(cfg, n_actions=4)
    assert small.state_dict()["encoder.net.0.weight"].shape == (8, 3, 8, 8)
    assert small.state_dict()["gru.weight_ih_l0"].shape == (3 * 128, 16 * 49)
    assert sum(p.numel() for p in small.parameters()) < sum(p.numel() for p in default.parameters())
    logits, values, h = small(obs(3, 2, 64), small.initial_hidden(2), torch.tensor([[1.0, 1.0], [0, 1], [0, 0]]))
    assert logits.shape == (3, 2, 4) and values.shape == (3, 2, 1) and h.shape == (1, 2, 128)
    assert small.features(obs(1, 2, 64)["rgb"][0]).shape == (2, 24, 7, 7)
    assert from_dict(ModelConfig, to_dict(cfg)) == cfg
    for bad, says in (([8, 16], "takes a list of 3 whole numbers"), ([8, 16, 0], "from 1 to 1024"),
                      (["a", "b", "c"], "takes a list of 3 whole numbers")):
        with pytest.raises(ConfigError, match=says):
            from_dict(ModelConfig, {"name": "cnn", "cnn_widths": bad})


def test_bfloat16_precision_runs_the_convolutions_and_the_grus_input_in_bf16_and_the_rest_in_float32():
    """`precision: bfloat16`: the encoder, the goal merge and the GRU's input projection compute in bf16
    (autocast) in sequences, the recurrence, heads, outputs and gradients stay float32; it gives what
    float32 gives within bf16's rounding, acting step by step too."""
    from objnav_train.models import agent_from_meta, agent_meta, model_config

    torch.manual_seed(0)
    exact = make_agent(model_config("cnn", encoder_weights="random"), value_heads=2)
    low = make_agent(model_config("cnn", encoder_weights="random", precision="bfloat16"), value_heads=2)
    low.load_state_dict(exact.state_dict())
    dtypes = {}
    for name, module in (("conv1", low.encoder.net[0]), ("merge", low.merge[0]), ("policy", low.policy)):
        module.register_forward_hook(lambda m, i, out, name=name: dtypes.update({name: out.dtype}))
    T, N = 8, 3
    o = obs(T, N, 64)
    starts = (torch.rand(T, N) < 0.3).float()
    h0 = torch.randn(1, N, 128)
    lg, v, h = low(o, h0, starts)
    assert dtypes == {"conv1": torch.bfloat16, "merge": torch.bfloat16, "policy": torch.float32}
    assert lg.dtype == v.dtype == h.dtype == torch.float32
    lg32, v32, h32 = exact(o, h0, starts)
    assert not torch.equal(lg, lg32) and torch.allclose(lg, lg32, atol=1e-3) and torch.allclose(h, h32, atol=0.05)
    (lg.square().sum() + v.sum()).backward()
    assert all(p.grad.dtype == torch.float32 for p in low.parameters() if p.grad is not None)
    with torch.no_grad():
        hs, steps = h0, []
        for t in range(T):
            lt, _, hs = low({k: x[t:t + 1] for k, x in o.items()}, hs * (1 - starts[t]).view(1, N, 1),
                            torch.zeros(1, N))
            steps.append(lt[0])
    # acting (a step: the GRU's fused float32 input projection) and learning (sequences: its bf16 one) agree
    # within bf16's rounding, as the two paths in float32 agree within float32's
    assert torch.allclose(torch.stack(steps), lg.detach(), atol=1e-4)
    meta = agent_meta(low)
    assert agent_from_meta(meta).cfg.precision == "bfloat16"
    del meta["config"]["precision"]  # a checkpoint from before the key: float32
    assert agent_from_meta(meta).cfg.precision == "float32"
    with pytest.raises(ObjnavError, match="precision"):
        model_config("cnn", precision="float16")


def test_bfloat16_frames_go_straight_to_bf16_with_the_bits_of_autocasts_cast_of_float32_frames():
    """In bfloat16 the cnn converts uint8 frames to bf16 directly (one copy fewer): every pixel value
    and the encoder's output and gradients are as casting the float32 frames under autocast gives."""
    from objnav_train.models import model_config

    v = torch.arange(256, dtype=torch.uint8)
    assert torch.equal(v.to(torch.bfloat16).div_(255.0), v.float().div_(255.0).to(torch.bfloat16))
    torch.manual_seed(0)
    agent = make_agent(model_config("cnn", encoder_weights="random", precision="bfloat16"))
    rgb = torch.randint(0, 256, (6, 64, 64, 3), dtype=torch.uint8)
    assert agent._images(rgb).dtype == torch.bfloat16

    def encoded(frames):
        agent.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            y = agent.encoder(frames).float()
        (y * torch.linspace(-1, 1, y.numel()).view_as(y)).sum().backward()
        return y.detach(), [p.grad.clone() for p in agent.encoder.parameters()]

    y, grads = encoded(agent._images(rgb))
    y_ref, grads_ref = encoded(rgb.float().div_(255.0).permute(0, 3, 1, 2))
    assert torch.equal(y, y_ref) and all(torch.equal(a, b) for a, b in zip(grads, grads_ref))
    assert torch.equal(agent.features(rgb), y)

import torch

from ppgail.train import stabilisers as S


def test_from_cfg_reads_selection(make_cfg):
    cfg = make_cfg("stabiliser=[ema,es_clip]")
    st = S.Stabilisers.from_cfg(cfg)
    assert st.active == ("ema", "es_clip") and "ema" in st and "disc_noise" not in st
    assert (st.ema_start, st.ema_every, st.clip_alpha) == (10, 5, 0.05)
    assert S.Stabilisers.from_cfg(make_cfg("stabiliser=[]")).active == ()


def test_disc_noise_decays_linearly_to_zero_at_half():
    assert S.disc_noise_std(0.01, 0, 100) == 0.01
    assert abs(S.disc_noise_std(0.01, 25, 100) - 0.005) < 1e-12
    assert S.disc_noise_std(0.01, 50, 100) == 0.0 == S.disc_noise_std(0.01, 90, 100)
    x = torch.zeros(1000, 4)
    assert S.add_state_noise(x, 0.0) is x
    assert abs(float(S.add_state_noise(x, 0.1).std()) - 0.1) < 0.01


def test_ema_starts_late_and_updates_every_fifth():
    lin = torch.nn.Linear(1, 1, bias=False)
    ema = S.make_ema(lin, beta=0.5)
    ran = []
    for g in range(21):
        lin.weight.data.fill_(float(g))
        ran.append(S.ema_update(ema, g, start=10, every=5))
        if g == 9:
            assert not S.ema_ready(ema)
    assert [g for g, r in enumerate(ran) if r] == [10, 15, 20]
    # 10 -> 0.5*10+0.5*15 = 12.5 -> 0.5*12.5+0.5*20 = 16.25
    assert abs(float(ema.ema_model.weight) - 16.25) < 1e-6


def test_param_decay():
    from ppgail.train import es

    st = {"prey/pin": es.init_state(torch.zeros(2), 1.0, 0.5, 2)}
    out = S.param_decay(st, 0.9)
    assert abs(out["prey/pin"].lr - 0.9) < 1e-12 and abs(out["prey/pin"].sigma - 0.45) < 1e-12

import pytest
import torch

from ppgail.config import compose


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
    yield


@pytest.fixture
def make_cfg(tmp_path):
    """``make_cfg("expert=couzin_prey", ...)``: the tiny debug config rooted at tmp_path."""

    def _make(*overrides, tiny=True):
        ov = (["debug=tiny", "tracker=none"] if tiny else []) + list(overrides)
        return compose(ov, root=tmp_path)

    return _make

"""The main job: co-evolutionary GAIL (thesis Algorithm 1).

    python train.py                                   # Couzin prey-only, <= 15 min on 2 CPU cores
    python train.py expert=video reward=shaped        # on a video-derived tracks table
    python train.py experiment=thesis_couzin_predator_prey device=cuda
    python train.py -m 'stabiliser=[ema],[ema,es_clip]' seed=0,1
    python train.py resume=true                       # continue the last checkpoint of this config

Everything happens in ``ppgail.stages.gail.run`` (the job) over ``ppgail.train.gail`` (Algorithm 1; docs/training.md). User errors (a bad
config value, an unreadable input file) print one line and exit with status 1
(``ppgail.cli.user_errors``; ``HYDRA_FULL_ERROR=1`` for the traceback).
"""

import hydra
from omegaconf import DictConfig

from ppgail.cli import user_errors
from ppgail.config import CONF_DIR


@hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
@user_errors
def main(cfg: DictConfig) -> None:
    from ppgail.stages.gail import run

    run(cfg)


if __name__ == "__main__":
    main()

"""Evaluation and explanation of trained policies (thesis ch. 6), one module per section of
the evaluation report (each has a ``report(ctx, out)`` writing its files and prose):

* :mod:`long_horizon` -- every source over ``evaluate.horizon`` steps from held-out states:
  swarm, inter-group and encoder-free metrics, figures, tracks tables (issue 11);
* :mod:`compare` -- swarm and predator metrics vs the expert band and the Couzin model (§6.1);
* :mod:`policy_maps` -- PIN turn and AN weight maps over neighbour positions (§6.2);
* :mod:`prediction` -- Monte-Carlo trajectory prediction errors, appendix E tables (§6.3);
* :mod:`leadership` -- attention importance, attention graphs and movies (§6.4);
* :mod:`clusters` -- PCA / KMeans / GMM of encoder transition embeddings (§5.4, appendix D);
* :mod:`movies` -- expert vs policy rollout movies; :mod:`style` -- shared figure style;
* :mod:`report` -- the context and outputs the sections share; :mod:`runs` -- which
  checkpoint is evaluated, under which config.
"""

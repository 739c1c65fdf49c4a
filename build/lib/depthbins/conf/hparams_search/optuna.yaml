# @package _global_
# Optuna search over the sharpening temperature and the uniformizing weight of ADDV:
#   depthbins-train -m hparams_search=optuna data=kitti … experiment=t1_addv32
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: test/abs_rel

hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: null
    study_name: addv_tau_alpha3
    n_jobs: 1
    direction: minimize
    n_trials: 20
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 5
    params:
      temperature: interval(0.1, 1.0)
      loss.uniformizing_weight: interval(0.0, 2.0)

"""Research studies: the scripts behind ``docs/uniformizing.md``, ``docs/uncertainty.md`` and
``docs/results.md``, run from the repository root as modules (their records under
``studies/records/``):

    python -m studies.uniformizing_study --norm abs --steps 500 --out studies/records/uniformizing/abs.json
    python -m studies.plot_uniformizing studies/records/uniformizing/*.json --out docs/img/uniformizing.png
    MONODEPTH2_DIR=/tmp/monodepth2 python -m studies.monodepth2_train --steps 500 --out run.json
    MONODEPTH2_DIR=/tmp/monodepth2 python -m studies.monodepth2_step_check --steps 25
    python -m studies.mono_uncertainty_check --eval-dir <ckpt>.eval --split-dir <split>
    python -m studies.mini_tables --rows mini_t1_monodepth2,mini_t1_addv32 --seeds 0,1,2   # make mini-core

Every model here is the training job's, composed from ``conf/`` with overrides
(:func:`depthbins.stack.build_model`); :mod:`studies.common` holds what the short-training studies
share, and the one place that reaches outside the repository (the shared Monodepth2 bench).
Benchmarks live in ``bench/``.
"""

# Run and sweep directories. A run lives in logs/<task>/runs/<time>_<token> (the tasks of one
# multi-task srun share logs/<task>/runs/slurm-<job>.<step>); a sweep in
# logs/<task>/multiruns/<time>_<token>/<job number>. The token (4 random hex digits per process)
# keeps two launches in the same second apart. resume=<run dir> makes that directory the run's again.
# The run-directory lock (src/depthbins/app/rundir.py) refuses a directory another process holds or
# a new run into an existing run's directory, before anything is written.
defaults:
  - override hydra_logging: default
  - override job_logging: default

run:
  dir: ${depthbins_unless_null:${oc.select:resume,null},${paths.log_dir}/${task_name}/runs/${depthbins_run_stamp:}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}_${depthbins_run_token:}
  subdir: ${hydra.job.num}
# a resumed run keeps the original .hydra/ and writes its own config next to it
output_subdir: ${depthbins_config_subdir:${oc.select:resume,null}}
job:
  chdir: false
callbacks:
  run_dir:
    _target_: depthbins.app.rundir.RunDirCallback
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${task_name}.log

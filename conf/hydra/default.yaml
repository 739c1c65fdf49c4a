# Run and sweep directories. A run lives in logs/<task>/runs/<time>; a sweep in
# logs/<task>/multiruns/<time>/<job number>. resume=<run dir> makes that directory the run's again.
defaults:
  - override hydra_logging: default
  - override job_logging: default

run:
  dir: ${depthbins_unless_null:${oc.select:resume,null},${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
# a resumed run keeps the original .hydra/ and writes its own config next to it
output_subdir: ${depthbins_config_subdir:${oc.select:resume,null}}
job:
  chdir: false
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${task_name}.log

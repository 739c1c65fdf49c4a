# Where things go. Every path can be overridden on the command line (paths.data_dir=/fast/disk).
# PROJECT_ROOT is set by depthbins' entry points to the repository that holds conf/.
root_dir: ${oc.env:PROJECT_ROOT,.}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
output_dir: ${hydra:runtime.output_dir}

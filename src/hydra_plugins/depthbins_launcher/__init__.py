"""depthbins' submitit launchers as Hydra plugins: Hydra instantiates a launcher only from the
``hydra_plugins`` namespace. What they change is :class:`depthbins.app.launchers.SubmititSweep`."""

from hydra_plugins.hydra_submitit_launcher.submitit_launcher import LocalLauncher as _HydraLocalLauncher
from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher as _HydraSlurmLauncher

from depthbins.app.launchers import SubmititSweep


class LocalLauncher(SubmititSweep, _HydraLocalLauncher):
    """submitit's local executor: time limit, SIGUSR2 warning and requeue into the same run, on this machine."""


class SlurmLauncher(SubmititSweep, _HydraSlurmLauncher):
    """submitit on a SLURM cluster: one array job per sweep, each row requeued into its own run."""

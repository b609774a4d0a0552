"""Plotting helpers (matplotlib). Each function returns the ``Figure`` and saves it if ``path``
is given. Axes are labelled with the model's state names, and units where the model declares them
(``state_units``). Phase colour maps are cyclic (``twilight``) by default; ``cmap="jet"`` gives the
paper's blue (0) to red (2 pi)."""

from ._forced import forced_response as forced_response
from ._forced import plot_forced_response as plot_forced_response
from ._forced import plot_reset_response as plot_reset_response
from ._forced import reset_response as reset_response
from ._noise import isophase_curves as isophase_curves
from ._noise import noisy_trajectory as noisy_trajectory
from ._noise import phase_diffusion_curves as phase_diffusion_curves
from ._noise import return_time_panels as return_time_panels
from ._nonsmooth import eta_response as eta_response
from ._nonsmooth import eta_response_plot as eta_response_plot
from ._nonsmooth import smoothing_convergence as smoothing_convergence
from ._nonsmooth import smoothing_convergence_plot as smoothing_convergence_plot
from ._nonsmooth import stick_slip_trajectories as stick_slip_trajectories
from ._phase_maps import phase_map as phase_map
from ._phase_maps import phase_sensitivity as phase_sensitivity
from ._phase_maps import phase_surface as phase_surface
from ._phase_maps import time_histories as time_histories
from ._prc import finite_prc_surface as finite_prc_surface
from ._prc import interaction_curve as interaction_curve
from ._prc import prc_curve as prc_curve
from ._style import model_name as model_name
from ._style import savefig as savefig
from ._sweep import cycle_sweep as cycle_sweep
from ._sweep import cycle_sweep_plot as cycle_sweep_plot

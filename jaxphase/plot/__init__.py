"""Plotting helpers (matplotlib). Each function returns the ``Figure`` and saves it if ``path``
is given. Every axis is labelled with its units; phase colour maps run blue (0) to red (2 pi)."""

from ._style import savefig as savefig
from ._phase_maps import (
    phase_map as phase_map,
    phase_surface as phase_surface,
    time_histories as time_histories,
)
from ._prc import (
    finite_prc_surface as finite_prc_surface,
    interaction_curve as interaction_curve,
    prc_curve as prc_curve,
)
from ._noise import (
    isophase_curves as isophase_curves,
    noisy_trajectory as noisy_trajectory,
    phase_diffusion_curves as phase_diffusion_curves,
    return_time_panels as return_time_panels,
)
from ._forced import plot_forced_response as plot_forced_response, plot_reset_response as plot_reset_response
from ._nonsmooth import eta_response_plot as eta_response_plot, smoothing_convergence_plot as smoothing_convergence_plot, stick_slip_trajectories as stick_slip_trajectories  # noqa: E501

"""The fixed-interval smoother over the forward filter's record (Bierman's square-root
information smoother, in the Rust core).

After-the-fact work can use the data on both sides of every epoch: the smoother runs backwards
over what the filter stored and gives, at each output epoch, the estimate from all the data.
Its consistency ratio per state, ``(x_smoothed - x_filter) / sqrt(σ_filter² - σ_smoothed²)``,
is about N(0, 1) when the model is right; its RMS per state goes into the summary.
"""

from __future__ import annotations

import numpy as np

from attrecon import _core
from attrecon.errors import AttreconError


def smooth_run(run) -> dict:
    """Smoothed ``t_s``, ``x`` (epochs x states), ``sigma`` (epochs x error states) and the
    consistency ratios' RMS per state of a filter run made with ``keep_record=True``. The
    record (the ``record_*`` arrays) leaves ``run.filter_result`` here: it is the largest
    thing a run holds (about 150 MB a day) and nothing after the smoother reads it."""
    try:
        # Only the ratios' RMS per state is reported, so the per-epoch ratios are not kept.
        smoothed = _core.estimator_smooth(run.filter_result, consistency=False)
    except ValueError as exc:
        raise AttreconError(f"the smoother cannot run on this filter record: {exc}") from exc
    # list() takes the keys at once: the filter's attitude is written meanwhile.
    for key in [key for key in list(run.filter_result) if key.startswith("record_")]:
        del run.filter_result[key]
    names = _core.estimator_layout()["error_names"]
    rms = np.asarray(smoothed["consistency_rms"])
    run.summary["smoother_consistency_rms"] = {
        name: (None if not np.isfinite(value) else float(value))
        for name, value in zip(names, rms, strict=True)
    }
    return smoothed

"""The stability and response queries (Eqs. 13, 14): flutter, root loci, state space,
frequency and time responses, parameter sweeps (synchronous or as jobs) and the RFA."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from app.client import bodies as b
from app.client.results import FlutterResult, FrequencyResponse, Job, RootLocus, StateSpace, Sweep, TimeResponse, parse
from app.client.transport import Resources
from app.schemas.stability import (
    FlutterQuery,
    FrequencyResponseQuery,
    RootLocusQuery,
    StateSpaceQuery,
    SweepQuery,
    TimeResponseQuery,
)

LOOP_DOC = """
        loop : {'open', 'closed'}
            ``closed``: the model's control system in the loop (Eq. 14 augmented
            with actuators, sensors and the law).
        law : dict, optional
            Closed loop: another law than the model's (``{"gain": [[...]]}``, a
            schedule, or ``A_c, B_c, C_c, D_c``)."""


def _flutter_body(flutter: Mapping[str, Any]) -> dict[str, Any]:
    """A sweep's flutter settings: a full query, or just its flight conditions."""
    f = dict(flutter)
    return f if "flight" in f else {"flight": f}


def _loop(body: dict[str, Any], loop: str | None, law: Mapping[str, Any] | None) -> dict[str, Any]:
    if loop is not None:
        body["loop"] = loop
    if law is not None:
        body["law"] = dict(law)
    return body


class Stability(Resources):
    """``/v1/models/{id}/flutter|root-locus|state-space|frequency-response|time-response|sweeps|sweep-jobs|rfa``."""

    def flutter(self, model_id: str, variation: Mapping[str, float] | None, flight: Mapping[str, Any],
                method: str = "state_space", *, damping: str = "GB_ba", q_rtol: float | None = None,
                loop: str = "open", law: Mapping[str, Any] | None = None) -> FlutterResult:
        """Every flutter and divergence crossing in a flight range for one actual case.

        Parameters
        ----------
        model_id : str
        variation : dict or None
            Parameter values of the actual case (others stay basic).
        flight : dict
            :func:`matched` or :func:`nonmatched` conditions.
        method : {'state_space', 'pk'}
            Root locus of Eq. 14 on the fitted Eq. 13 approximation, or p-k on
            the tabulated GAFs.
        damping : {'GB_ba', 'GB_b'}
            Eq. 21 damping (default) or the basic GB_b of Eq. 15.
        q_rtol : float, optional
            Relative tolerance of the located crossings.{LOOP_DOC}

        Examples
        --------
        >>> r = fx.flutter("md_...", {"k_theta": 470}, matched(1.225, V_range=(1, 110)))  # doctest: +SKIP
        >>> r.flutter.velocity, r.flutter.frequency_hz                  # doctest: +SKIP
        (88.3, 8.33)
        """
        b.check_choice(method, ("state_space", "pk"), "method")
        body: dict[str, Any] = {"variation": b.variation(variation), "flight": dict(flight), "method": method,
                                "damping": damping}
        if q_rtol is not None:
            body["q_rtol"] = float(q_rtol)
        body = b.checked_body(FlutterQuery, _loop(body, loop, law))
        return parse("flutter", self._post(f"/v1/models/{model_id}/flutter", body).json())

    def root_locus(self, model_id: str, variation: Mapping[str, float] | None, flight: Mapping[str, Any],
                   format: str = "json", *, plot: str = "root_locus", symbol_every: float | None = None,
                   include_lags: bool = False, damping: str = "GB_ba", loop: str = "open",
                   law: Mapping[str, Any] | None = None) -> RootLocus | bytes:
        """Root-locus branches of Eq. 14 vs dynamic pressure, as data or a plot.

        Parameters
        ----------
        format : {'json', 'svg', 'png'}
            ``json`` returns a :class:`RootLocus`; ``svg``/``png`` the image bytes.
        plot : {'root_locus', 'vg'}
            Im vs Re, or frequency and damping vs q.
        symbol_every : float, optional
            Plot symbols every Δq (the paper's Figs. 7-8 use 0.5 and 1 psi).
        include_lags : bool
            Include the aerodynamic lag branches.{LOOP_DOC}

        Examples
        --------
        >>> svg = fx.root_locus("md_...", {"k_theta": 16.45}, matched(1.225, V_range=(1, 110)), format="svg")  # doctest: +SKIP
        >>> Path("locus.svg").write_bytes(svg)                         # doctest: +SKIP
        """
        b.check_choice(format, ("json", "svg", "png"))
        b.check_choice(plot, ("root_locus", "vg"), "plot")
        body: dict[str, Any] = {"variation": b.variation(variation), "flight": dict(flight), "format": format,
                                "plot": plot, "include_lags": bool(include_lags), "damping": damping}
        if symbol_every is not None:
            body["symbol_every"] = float(symbol_every)
        r = self._post(f"/v1/models/{model_id}/root-locus", b.checked_body(RootLocusQuery, _loop(body, loop, law)))
        return self._bytes_or(r, format, "root_locus")

    def state_space(self, model_id: str, variation: Mapping[str, float] | None, q: float, V: float,
                    format: str = "json", *, damping: str = "GB_ba", loop: str = "none",
                    law: Mapping[str, Any] | None = None) -> StateSpace | bytes:
        """The Eq. 14 system matrix A (and B) of an actual case at dynamic pressure ``q`` and velocity ``V``.

        ``format='json'`` returns a :class:`StateSpace` with numpy arrays;
        ``'npz'`` the bytes of an ``.npz`` with ``A``, ``B`` (if any) and ``states``.
        ``loop='none'`` is Eq. 14 alone; ``'open'`` adds the actuators (inputs:
        commands, outputs: sensors); ``'closed'`` closes the model's law (or ``law``).

        Examples
        --------
        >>> ss = fx.state_space("md_...", {"k_theta": 16.45}, q=1000.0, V=40.0)  # doctest: +SKIP
        >>> np.linalg.eigvals(ss.A).real.max() < 0                      # doctest: +SKIP
        True
        """
        b.check_choice(format, ("json", "npz"))
        body = {"variation": b.variation(variation), "dynamic_pressure": float(q), "velocity": float(V),
                "damping": damping, "format": format}
        r = self._post(f"/v1/models/{model_id}/state-space", b.checked_body(StateSpaceQuery, _loop(body, loop, law)))
        return self._bytes_or(r, format, "state_space")

    @staticmethod
    def _sweep_body(parameters: Mapping[str, Sequence[float]], flutter: Mapping[str, Any] | None, format: str,
                    fixed: Mapping[str, float] | None, frequencies: bool, n_modes: int | None) -> dict[str, Any]:
        if not parameters:
            raise ValueError("parameters: give one or two parameter grids")
        body: dict[str, Any] = {"parameters": {str(k): [float(x) for x in v] for k, v in parameters.items()},
                                "fixed": b.variation(fixed, "fixed"), "frequencies": bool(frequencies), "format": format}
        if n_modes is not None:
            body["n_modes"] = int(n_modes)
        if flutter is not None:
            body["flutter"] = _flutter_body(flutter)
        return b.checked_body(SweepQuery, body)

    def sweep(self, model_id: str, parameters: Mapping[str, Sequence[float]], flutter: Mapping[str, Any] | None = None,
              format: str = "json", *, fixed: Mapping[str, float] | None = None, frequencies: bool = True,
              n_modes: int | None = None) -> Sweep | bytes:
        """Frequencies and flutter over a 1-D or 2-D grid of variation values, synchronously.

        Parameters
        ----------
        parameters : dict
            One or two parameter names → grid values.
        flutter : dict, optional
            Flight conditions (:func:`matched`/:func:`nonmatched`), or a
            full ``{"flight": ..., "method": ..., "damping": ...}``; adds
            q_F, f_F and divergence q per point.
        format : {'json', 'csv', 'svg', 'png'}
            ``json`` returns a :class:`Sweep`; the others return bytes
            (one CSV row per point, or a frequency / flutter-boundary plot).
        fixed : dict, optional
            Other parameters held at these values.
        frequencies : bool
            Include natural frequencies.
        n_modes : int, optional

        Notes
        -----
        More than 400 flutter points are refused with 413; use
        :meth:`submit_sweep`.

        Examples
        --------
        >>> k = np.geomspace(14.1, 9870, 40)
        >>> s = fx.sweep("md_...", {"k_theta": k}, flutter=matched(1.225, V_range=(1, 110)))  # doctest: +SKIP
        >>> s.flutter_dynamic_pressure[:2]                              # doctest: +SKIP
        array([ 994.8, 1019.8])
        """
        b.check_choice(format, ("json", "csv", "svg", "png"))
        r = self._post(f"/v1/models/{model_id}/sweeps",
                       self._sweep_body(parameters, flutter, format, fixed, frequencies, n_modes))
        return self._bytes_or(r, format, "sweep")

    def submit_sweep(self, model_id: str, parameters: Mapping[str, Sequence[float]],
                     flutter: Mapping[str, Any] | None = None, *, fixed: Mapping[str, float] | None = None,
                     frequencies: bool = True, n_modes: int | None = None) -> Job:
        """Queue a sweep as a background job (any size); see :meth:`sweep` for the arguments.

        Examples
        --------
        >>> job = fx.submit_sweep("md_...", {"k_theta": np.geomspace(10, 1e4, 2000)}, matched(1.225, V_range=(1, 110)))  # doctest: +SKIP
        >>> csv = fx.download(fx.wait_for_job(job.id).id, "csv")       # doctest: +SKIP
        """
        body = self._sweep_body(parameters, flutter, "json", fixed, frequencies, n_modes)
        return parse("job", self._post(f"/v1/models/{model_id}/sweep-jobs", body, job=True).json())

    def download(self, job_id: str, format: str = "json") -> Sweep | bytes:
        """A finished sweep job's result: a :class:`Sweep` (``json``) or CSV/SVG/PNG bytes.

        Examples
        --------
        >>> Path("sweep.csv").write_bytes(fx.download("job_...", "csv"))  # doctest: +SKIP
        """
        b.check_choice(format, ("json", "csv", "svg", "png"))
        r = self._t.request("GET", f"/v1/jobs/{job_id}/download", params={"format": format})
        return self._bytes_or(r, format, "sweep")

    def rfa(self, model_id: str, format: str = "json") -> dict[str, Any] | bytes:
        """The fitted Eq. 13 matrices (A0 = Q_bb(0), A1, A2, D, E, R) and fit diagnostics.

        ``json`` returns a dict whose numeric lists are numpy arrays; ``npz``
        the bytes of an ``.npz`` that also holds the tabulated ``tab_k`` and
        ``tab_Q`` (Q_bb of Eq. 12).

        Examples
        --------
        >>> r = fx.rfa("md_...")                                        # doctest: +SKIP
        >>> r["D"].shape, r["n_aero_states"]                            # doctest: +SKIP
        ((14, 8), 8)
        """
        b.check_choice(format, ("json", "npz"))
        r = self._t.request("GET", f"/v1/models/{model_id}/rfa", params={"format": format})
        if format == "npz":
            return r.content
        return parse("rfa", r.json())

    def rfa_plot(self, model_id: str, terms: Sequence[tuple[int, int]] = ((0, 0),), format: str = "svg") -> bytes:
        """Tabulated vs fitted GAF terms Q_bb[i, j](ik) (0-based), as SVG or PNG bytes.

        Examples
        --------
        >>> png = fx.rfa_plot("md_...", terms=[(0, 0), (1, 2)], format="png")  # doctest: +SKIP
        """
        b.check_choice(format, ("svg", "png"))
        if not terms:
            raise ValueError("terms: give at least one (row, column) pair")
        spec = ";".join(f"{int(i)},{int(j)}" for i, j in terms)
        return self._t.request("GET", f"/v1/models/{model_id}/rfa/plot", params={"terms": spec, "format": format}).content


    def frequency_response(self, model_id: str, variation: Mapping[str, float] | None, q: float, V: float, *,
                           omega_range: Sequence[float] = (0.1, 1000.0), n_points: int = 400, damping: str = "GB_ba",
                           law: Mapping[str, Any] | None = None, format: str = "json") -> FrequencyResponse | bytes:
        """Open-loop responses from actuator commands (and gusts) to sensors at (q, V), and the loop margins.

        Parameters
        ----------
        omega_range : (low, high)
            Frequencies in rad/s, log-spaced over ``n_points``.
        law : dict, optional
            The law whose single-loop gain and phase margins are computed (default the model's).
        format : {'json', 'svg', 'png'}
            ``json`` returns a :class:`FrequencyResponse`; the others a Bode plot's bytes.

        Examples
        --------
        >>> fr = fx.frequency_response("md_...", None, q=2.0, V=2.0, law={"gain": [[-1.0]]})  # doctest: +SKIP
        >>> fr.margins["gain_margin_db"]                                # doctest: +SKIP
        6.2
        """
        b.check_choice(format, ("json", "svg", "png"))
        body = _loop({"variation": b.variation(variation), "dynamic_pressure": float(q), "velocity": float(V),
                      "omega_range": [float(w) for w in omega_range], "n_points": int(n_points), "damping": damping,
                      "format": format}, None, law)
        r = self._post(f"/v1/models/{model_id}/frequency-response", b.checked_body(FrequencyResponseQuery, body))
        return self._bytes_or(r, format, "frequency_response")

    def time_response(self, model_id: str, variation: Mapping[str, float] | None, q: float, V: float, *,
                      input: Mapping[str, Any] | None = None, t_end: float = 2.0, n_steps: int = 1000,
                      loop: str = "closed", law: Mapping[str, Any] | None = None, damping: str = "GB_ba",
                      format: str = "json") -> TimeResponse | bytes:
        """Sensor outputs and surface deflections after a command step or a 1 - cos gust at (q, V).

        Parameters
        ----------
        input : dict, optional
            ``{"type": "step", "surface": 0, "amplitude": 0.01, "t0": 0}`` (the
            default is a unit step on surface 0) or ``{"type": "gust",
            "amplitude": w_g, "duration": seconds}``.
        t_end, n_steps : float, int
            Time span (s) and samples.
        format : {'json', 'svg', 'png'}
            ``json`` returns a :class:`TimeResponse`; the others a plot's bytes.{LOOP_DOC}

        Examples
        --------
        >>> tr = fx.time_response("md_...", None, q=1.0, V=1.4, input={"amplitude": 0.01}, loop="open")  # doctest: +SKIP
        >>> tr.deflections[-1]                                          # doctest: +SKIP
        array([0.01])
        """
        b.check_choice(format, ("json", "svg", "png"))
        body: dict[str, Any] = {"variation": b.variation(variation), "dynamic_pressure": float(q), "velocity": float(V),
                                "t_end": float(t_end), "n_steps": int(n_steps), "damping": damping, "format": format}
        if input is not None:
            body["input"] = dict(input)
        r = self._post(f"/v1/models/{model_id}/time-response", b.checked_body(TimeResponseQuery, _loop(body, loop, law)))
        return self._bytes_or(r, format, "time_response")


for _name in ("flutter", "root_locus", "time_response"):
    _fn = getattr(Stability, _name)
    _fn.__doc__ = _fn.__doc__.replace("{LOOP_DOC}", LOOP_DOC)

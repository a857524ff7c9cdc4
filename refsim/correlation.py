"""The fitted suspension-viscosity correlation as a data file others can load: its schema and loader
(the writer, ``refsim fit --export``, is :mod:`refsim.export`).

A sweep's fits (:func:`refsim.sweep.fit_sweep`) are written as one JSON document of the schema
``refsim.viscosity-correlation``, version 1 (documented in the user guide, "Exporting the viscosity
correlation"), plus a CSV beside it for spreadsheets::

    {"schema": "refsim.viscosity-correlation", "schema_version": 1, "refsim_version": ...,
     "relative_viscosity": [ one entry per (method, N, body force): model "einstein-cubic",
                             mu_s/mu_f = 1 + 2c + k c^3, k with its standard error and covariance,
                             validity range of c and f_p, R/a, carrier, the fitted points ],
     "power_law":          [ one table per (method, N) where body forces were swept: n(c), M(c) of
                             (13) at the swept concentrations, interpolated piecewise linearly in c
                             (n) and in c for ln M ]}

:func:`load` (also :func:`load_correlation`, which is :func:`refsim.load_correlation`) reads it back as a :class:`Correlation`,
``corr(c) -> mu_s/mu_f``.  The file is data only: it is parsed with :func:`json.loads` (NaN and
Infinity refused), never evaluated; a formula in it is text for people, the loader knows each model
by its name.  Outside the fitted range of c the loader refuses (:class:`OutOfRangeError`): refsim
does not extrapolate a fit.
"""
from __future__ import annotations

import json
import math

import numpy as np

SCHEMA = "refsim.viscosity-correlation"
SCHEMA_VERSION = 1
CUBIC_MODEL = "einstein-cubic"
POWER_LAW_MODEL = "power-law-13"
CSV_COLUMNS = ("schema", "schema_version", "refsim_version", "table", "method", "n_particles", "R_over_a",
               "body_force", "carrier", "behavior_index", "consistency", "c", "c_placed", "runs", "mu_rel",
               "mu_rel_std", "mu_rel_err", "mu_rel_fit", "k", "k_err", "n", "n_err", "M", "M_err",
               "body_forces", "c_min", "c_max", "f_p_min", "f_p_max")
_ANY = object()

DESCRIPTION = (
    "Relative viscosity mu_s(c)/mu_f of a proppant suspension in a 2D channel against the proppant area "
    "fraction c (eq. 29), fitted by refsim to a sweep of simulations (refsim fit SWEEP --export). "
    "relative_viscosity: per (method, N, body force) the model 1 + 2c + k c^3 (the form of eq. 34 of the "
    "paper, whose k = 28.5), k by least squares at the placed concentrations; valid for c in "
    "[validity.c_min, validity.c_max] and at the driving force f_p it was measured at (for a "
    "non-Newtonian suspension mu_s is the apparent viscosity (12) at that f_p). power_law: per (method, N), "
    "where a range of body forces was swept, the behaviour index n and consistency M of eq. (13) "
    "(ln v_av = C + (1/n) ln f_p) at each swept c, interpolated piecewise linearly in c (n) and in c for "
    "ln M, valid between the first and last node only. Standard errors are one sigma. Units: the paper's "
    "reduced units (2D: M in mass time^(n-2) per unit length, f_p force per unit area).")


def _finite(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


class CorrelationError(ValueError):
    """A correlation file that cannot be used: unreadable, another schema or version, malformed, or the
    entry asked for is not in it."""


class OutOfRangeError(CorrelationError):
    """A concentration outside the range a correlation was fitted on (refsim does not extrapolate)."""


# --------------------------------------------------------------------------- export
def _reject_constant(name):
    raise CorrelationError(f"non-standard JSON constant {name} (the schema has no NaN or Infinity)")


def _need(cond, where, what):
    if not cond:
        raise CorrelationError(f"{where}: {what}")


def _num(d, key, where, optional=False, positive=False):
    v = d.get(key) if isinstance(d, dict) else None
    if v is None and optional:
        return float("nan")
    _need(_finite(v), where, f"{key} must be a finite number, got {v!r}")
    _need(not positive or v > 0, where, f"{key} must be > 0, got {v!r}")
    return float(v)


def read(path) -> dict:
    """Read and validate a correlation file; returns the document.  Raises :class:`CorrelationError`."""
    from .storage import MAX_JSON_BYTES, _no_duplicates, read_regular
    try:   # a regular file of bounded size only: no FIFO, device or endless read
        text = read_regular(path, MAX_JSON_BYTES, "correlation file").decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CorrelationError(f"{path}: cannot read the correlation file ({exc})") from None
    try:
        doc = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise CorrelationError(f"{path}: not a JSON correlation file (nested too deeply)") from None
    except (json.JSONDecodeError, ValueError) as exc:
        if isinstance(exc, CorrelationError):
            raise CorrelationError(f"{path}: {exc}") from None
        raise CorrelationError(f"{path}: not a JSON correlation file ({exc})") from None
    except CorrelationError as exc:
        raise CorrelationError(f"{path}: {exc}") from None
    _need(isinstance(doc, dict), path, "not a correlation file (a JSON object was expected)")
    schema, version = doc.get("schema"), doc.get("schema_version")
    _need(schema == SCHEMA, path, f"unknown schema {schema!r} (this refsim reads {SCHEMA!r})")
    _need(isinstance(version, int) and not isinstance(version, bool) and version == SCHEMA_VERSION, path,
          f"unknown {SCHEMA} version {version!r} (this refsim reads version {SCHEMA_VERSION}; "
          "a newer file needs a newer refsim)")
    for key in ("relative_viscosity", "power_law"):
        _need(isinstance(doc.get(key), list), path, f"{key} must be a list")
    for i, e in enumerate(doc["relative_viscosity"]):
        where = f"{path}: relative_viscosity[{i}]"
        _check_common(e, where)
        model = _model(e, CUBIC_MODEL, where)
        _num(model.get("parameters"), "k", where)
        _num(model.get("standard_errors"), "k", where, optional=True)
        _need(_finite(e.get("body_force")) or e.get("body_force") is None, where, "body_force must be a number or null")
    for i, e in enumerate(doc["power_law"]):
        where = f"{path}: power_law[{i}]"
        _check_common(e, where)
        model = _model(e, POWER_LAW_MODEL, where)
        nodes = e.get("nodes")
        _need(isinstance(nodes, list) and nodes, where, "nodes must be a non-empty list")
        cs = []
        for j, nd in enumerate(nodes):
            cs.append(_num(nd, "c", f"{where}.nodes[{j}]"))
            _num(nd, "n", f"{where}.nodes[{j}]", positive=True)
            _num(nd, "M", f"{where}.nodes[{j}]", positive=True)
            _num(nd, "n_err", f"{where}.nodes[{j}]", optional=True)
            _num(nd, "M_err", f"{where}.nodes[{j}]", optional=True)
        _need(all(a < b for a, b in zip(cs, cs[1:])), where, "node concentrations must increase")
        _need(cs[0] == e["validity"]["c_min"] and cs[-1] == e["validity"]["c_max"], where,
              "validity must span the nodes")
    return doc


def _model(entry, name, where):
    """The ``model`` table of ``entry``, which must be the model ``name``."""
    model = entry.get("model")
    _need(isinstance(model, dict) and model.get("name") == name, where,
          f"unknown model {model.get('name') if isinstance(model, dict) else model!r} (known: {name})")
    return model


def _check_common(e, where):
    _need(isinstance(e, dict), where, "must be an object")
    _need(isinstance(e.get("method"), str), where, "method must be a string")
    _need(isinstance(e.get("n_particles"), int) and not isinstance(e.get("n_particles"), bool), where,
          "n_particles must be an integer")
    _num(e, "resolution_R_over_a", where, positive=True)
    _need(isinstance(e.get("carrier"), dict) and e["carrier"].get("type") in ("newtonian", "power-law"), where,
          "carrier.type must be 'newtonian' or 'power-law'")
    v = e.get("validity")
    lo, hi = _num(v, "c_min", where), _num(v, "c_max", where)
    _need(0 <= lo <= hi <= 1, where, f"validity must satisfy 0 <= c_min <= c_max <= 1, got [{lo}, {hi}]")


def _label(e) -> str:
    g = e.get("body_force", _ANY)
    gs = "" if g is _ANY else (", g = default" if g is None else f", g = {g:g}")
    return f"{e['method']}, N = {e['n_particles']}{gs}"


def _select(entries, what, path, **sel):
    sel = {k: v for k, v in sel.items() if v is not _ANY}
    hit = [e for e in entries if all(e.get(k, _ANY) == v for k, v in sel.items())]
    if len(hit) == 1:
        return hit[0]
    have = "; ".join(_label(e) for e in entries) or "none"
    asked = ", ".join(f"{k}={v!r}" for k, v in sel.items()) or "no selection"
    if not hit:
        raise CorrelationError(f"{path}: no {what} entry matches {asked} (the file holds: {have})")
    raise CorrelationError(f"{path}: {len(hit)} {what} entries match {asked}; choose one with method=, "
                           f"n_particles=, body_force= (the file holds: {have})")


def _out(x):
    return float(x) if np.ndim(x) == 0 else x


class Correlation:
    """A loaded correlation: ``corr(c)`` is mu_s/mu_f by 1 + 2c + k c^3 for c in :attr:`c_range`.

    Where the file holds a power-law table for the same method and N, :meth:`n` and :meth:`M` (and
    their standard errors) interpolate it within :attr:`power_law_range`.  Every evaluation accepts a
    scalar or an array and raises :class:`OutOfRangeError` if any c is outside the fitted range (or
    not a number): refsim does not extrapolate.

    Attributes: ``method``, ``n_particles``, ``body_force`` (None: the method's default),
    ``resolution`` (R/a), ``carrier`` (dict), ``k``, ``k_err``, ``c_range``, ``f_p_range``,
    ``entry`` and ``table`` (the raw JSON objects), ``refsim_version`` (of the export).
    """

    def __init__(self, entry: dict, table: dict | None, doc: dict, path):
        self.entry, self.table, self.path = entry, table, str(path)
        self.refsim_version = doc.get("refsim_version")
        self.method, self.n_particles = entry["method"], entry["n_particles"]
        self.body_force = entry.get("body_force")
        self.resolution = float(entry["resolution_R_over_a"])
        self.carrier = dict(entry["carrier"])
        self.k = float(entry["model"]["parameters"]["k"])
        self.k_err = _num(entry["model"]["standard_errors"], "k", path, optional=True)
        v = entry["validity"]
        self.c_range = (float(v["c_min"]), float(v["c_max"]))
        self.f_p_range = (v.get("f_p_min"), v.get("f_p_max"))
        if table is not None:
            nodes = table["nodes"]
            self._c = np.array([nd["c"] for nd in nodes], float)
            self._n = np.array([nd["n"] for nd in nodes], float)
            self._lnM = np.log([nd["M"] for nd in nodes])
            self._n_se = np.array([_num(nd, "n_err", path, optional=True) for nd in nodes])
            self._lnM_se = np.array([_num(nd, "M_err", path, optional=True) for nd in nodes]) / np.exp(self._lnM)
            self.power_law_range = (float(self._c[0]), float(self._c[-1]))
        else:
            self.power_law_range = None

    def __repr__(self):
        return (f"Correlation({_label(self.entry)}, R/a = {self.resolution:g}, k = {self.k:.6g} +- {self.k_err:.2g}, "
                f"c in [{self.c_range[0]:g}, {self.c_range[1]:g}])")

    @property
    def has_power_law(self) -> bool:
        return self.table is not None

    def _check(self, c, rng, what):
        arr = np.asarray(c, dtype=float)
        bad = ~((arr >= rng[0]) & (arr <= rng[1]))
        if np.any(bad):
            raise OutOfRangeError(
                f"c = {float(arr[bad].flat[0])!r} is outside the range the {what} was fitted on, "
                f"[{rng[0]:g}, {rng[1]:g}] ({_label(self.entry)}, R/a = {self.resolution:g}; {self.path}); "
                "refsim does not extrapolate")
        return arr

    def __call__(self, c):
        """mu_s(c)/mu_f = 1 + 2c + k c^3."""
        c = self._check(c, self.c_range, "relative viscosity")
        return _out(1 + 2 * c + self.k * c ** 3)

    def stderr(self, c):
        """Standard error of ``corr(c)`` from that of k: c^3 k_err (NaN if k has none)."""
        c = self._check(c, self.c_range, "relative viscosity")
        return _out(c ** 3 * self.k_err)

    def _interp(self, c, which):
        if self.table is None:
            raise CorrelationError(f"{self.path}: no power-law table for {self.method}, N = {self.n_particles} "
                                   "(export a sweep with several --body-forces)")
        values, se = (self._n, self._n_se) if which == "n" else (self._lnM, self._lnM_se)
        c = self._check(c, self.power_law_range, "power law (13)")
        if self._c.size == 1:
            return np.full(c.shape, values[0]), np.full(c.shape, se[0])
        i = np.clip(np.searchsorted(self._c, c, side="right") - 1, 0, self._c.size - 2)
        t = (c - self._c[i]) / (self._c[i + 1] - self._c[i])
        return (1 - t) * values[i] + t * values[i + 1], np.hypot((1 - t) * se[i], t * se[i + 1])

    def n(self, c):
        """Behaviour index n(c) of (13), piecewise linear in c between the table's nodes."""
        return _out(self._interp(c, "n")[0])

    def n_stderr(self, c):
        """Standard error of n(c): the nodes' errors combined in quadrature with the interpolation weights."""
        return _out(self._interp(c, "n")[1])

    def M(self, c):
        """Consistency M(c) of (13) (absolute, reduced units), ln M piecewise linear in c between the nodes."""
        return _out(np.exp(self._interp(c, "M")[0]))

    def M_stderr(self, c):
        """Standard error of M(c): M(c) times the interpolated standard error of ln M."""
        lnM, se = self._interp(c, "M")
        return _out(np.exp(lnM) * se)


def load(path, *, method=_ANY, n_particles=_ANY, body_force=_ANY) -> Correlation:
    """Load the correlation of one (method, N, body force) from an export file.

    A file with one relative-viscosity entry needs no selection; otherwise select with ``method=``,
    ``n_particles=`` and ``body_force=`` (None selects the method's default body force).  The power-law
    table of the same method and N, if any, is attached.  Raises :class:`CorrelationError` for an
    unreadable file, another schema or version, or a selection that matches none or several entries.
    """
    doc = read(path)
    entry = _select(doc["relative_viscosity"], "relative_viscosity", path, method=method,
                    n_particles=n_particles, body_force=body_force)
    tables = [t for t in doc["power_law"] if (t["method"], t["n_particles"]) == (entry["method"], entry["n_particles"])]
    return Correlation(entry, tables[0] if tables else None, doc, path)


def load_correlation(path, **select) -> Correlation:
    """Load a viscosity correlation written by ``refsim fit SWEEP --export FILE.json``.

    Returns a :class:`refsim.correlation.Correlation` ``corr``: ``corr(c)`` is mu_s(c)/mu_f by the
    fitted 1 + 2c + k c^3 (the form of (34)), ``corr.stderr(c)`` its standard error; where the file
    holds a power-law table of (13) for the same method and N, ``corr.n(c)``, ``corr.M(c)`` (and
    ``n_stderr``, ``M_stderr``) interpolate it (n and ln M piecewise linear in c).  A concentration
    outside the fitted range raises :class:`refsim.correlation.OutOfRangeError` (no extrapolation).

    ``select``: ``method=``, ``n_particles=``, ``body_force=`` (None: the method's default), needed
    when the file holds several fits.  An unreadable file, another schema, an unknown schema version
    or a selection matching none or several fits raises :class:`refsim.correlation.CorrelationError`
    (a ValueError).  The file is parsed as JSON only, never evaluated.
    """
    return load(path, **select)

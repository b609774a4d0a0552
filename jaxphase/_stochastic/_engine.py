"""The streaming SDE engine: a fixed-step scheme inside ``lax.scan`` over a stacked ensemble,
with section crossings detected, interpolated and accumulated on the fly.

Memory is bounded by the ensemble size, not the number of steps: the carry holds the current
states, per-(path, section) running sums of return times, and fixed-size buffers of the first
``max_store`` crossings and ``max_strobe`` stroboscopic points. Noise for path ``p`` and chunk
``c`` comes from ``fold_in(fold_in(key, p), c)``, so a path's noise does not depend on how many
paths run beside it (reproducible from the seed, ensemble-size independent).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.random as jr
import numpy as np

from .._aot import exported_jit
from .._hostchecks import no_host_checks
from .._sharding import shard_batch


class EngineOutput(eqx.Module):
    y: jax.Array  # (P, n_ext) final states
    alive: jax.Array  # (P,) all states stayed finite
    count: jax.Array  # (P, S) number of return intervals
    total: jax.Array  # (P, S) sum of return times
    total_sq: jax.Array  # (P, S) sum of squared return times
    ncross: jax.Array  # (P, S) number of counted crossings
    first: jax.Array  # (P, S) time of the first counted crossing (NaN if none)
    buffer: jax.Array  # (P, S, K, 1 + dim): [return time (NaN for the first), crossing point]
    strobe: jax.Array  # (P, Ks, dim) states at t0 + k * strobe_period, k = 1..Ks


def path_keys(key, num_paths):
    return jax.vmap(lambda p: jr.fold_in(key, p))(jnp.arange(num_paths))


def start_states(model, key, y0):
    """``(keys, y)``: each path's key ``fold_in(key, path)`` and its initial extended state from
    the oscillator state ``y0[path]`` (auxiliary noise processes drawn from their stationary law
    with the key ``fold_in(keys[path], 2**31 - 1)``, which the noise increments never use)."""
    keys = path_keys(key, y0.shape[0])
    init_keys = jax.vmap(lambda k: jr.fold_in(k, 2**31 - 1))(keys)
    return keys, jax.vmap(model.initial_state)(init_keys, y0)


start_states_jit = exported_jit(no_host_checks(start_states), "stochastic.start_states")


def chunk_noise(keys, c, chunk_len, m, dt):
    """(L, P, m) increments dW ~ N(0, dt) and space-time Lévy areas H ~ N(0, dt/12)."""
    z = jax.vmap(lambda k: jr.normal(jr.fold_in(k, c), (chunk_len, 2, m)))(keys)
    z = jnp.moveaxis(z, 0, 1)  # (L, P, 2, m)
    return jnp.sqrt(dt) * z[:, :, 0], jnp.sqrt(dt / 12) * z[:, :, 1]


@exported_jit
@no_host_checks
def run_engine(
    model,
    sections,
    scheme,
    y0,
    keys,
    dt,
    t0,
    transient,
    strobe_period,
    args,
    num_chunks: int,
    chunk_len: int,
    max_store: int,
    max_strobe: int,
) -> EngineOutput:
    P, dim, m, S = y0.shape[0], model.dim, model.noise_dim, len(sections)
    rearm = jnp.stack([s.rearm for s in sections])

    def gvals(Y):  # Y (P, dim) -> (P, S)
        return jnp.stack([jax.vmap(s.g)(Y) for s in sections], axis=-1)

    def admissible(Yc):  # Yc (P, S, dim) -> (P, S)
        return jnp.stack([jax.vmap(s.admissible)(Yc[:, j]) for j, s in enumerate(sections)], -1)

    def is_jump(g0, g1):
        return jnp.stack([s.is_jump(g0[:, j], g1[:, j]) for j, s in enumerate(sections)], -1)

    winding = jnp.asarray([bool(s.winding) for s in sections])
    pi_, si_ = jnp.arange(P)[:, None], jnp.arange(S)[None, :]
    zeros = jnp.zeros((P, S))
    carry0 = dict(
        y=y0,
        g=gvals(y0[:, :dim]),
        armed=jnp.zeros((P, S), bool),
        alive=jnp.ones(P, bool),
        last=zeros,
        count=jnp.zeros((P, S), jnp.int32),
        total=zeros,
        total_sq=zeros,
        ncross=jnp.zeros((P, S), jnp.int32),
        first=jnp.full((P, S), jnp.nan),
        wind=jnp.zeros((P, S), jnp.int32),
        wmax=jnp.zeros((P, S), jnp.int32),
        buffer=jnp.full((P, S, max_store, 1 + dim), jnp.nan),
        strobe=jnp.full((P, max(max_strobe, 1), dim), jnp.nan),
    )

    def bookkeep(c, t, y, y1, alive, g1):
        g0 = c["g"]
        jump = is_jump(g0, g1)
        cross = (g0 < 0) & (g1 >= 0) & ~jump & alive[:, None]
        down = (g0 >= 0) & (g1 < 0) & ~jump & alive[:, None]
        wind = c["wind"] + cross - down
        record = wind > c["wmax"]
        s = jnp.where(cross, g0 / jnp.where(cross, g0 - g1, 1.0), 0.0)
        tc = t + s * dt
        yc = y[:, None, :dim] + s[..., None] * (y1 - y)[:, None, :dim]  # (P, S, dim)
        gate = jnp.where(winding[None, :], record, c["armed"])
        counted = cross & gate & admissible(yc) & (tc >= transient)
        has_prev = c["ncross"] > 0
        rt = tc - c["last"]
        ok = counted & has_prev
        idx = jnp.where(counted & (c["ncross"] < max_store), c["ncross"], max_store)
        rec = jnp.concatenate([jnp.where(has_prev, rt, jnp.nan)[..., None], yc], -1)
        out = dict(
            y=y1,
            g=g1,
            alive=alive,
            armed=(c["armed"] & ~counted) | (g1 < -rearm),
            last=jnp.where(counted, tc, c["last"]),
            count=c["count"] + ok,
            total=c["total"] + jnp.where(ok, rt, 0.0),
            total_sq=c["total_sq"] + jnp.where(ok, rt**2, 0.0),
            ncross=c["ncross"] + counted,
            first=jnp.where(counted & ~has_prev, tc, c["first"]),
            buffer=c["buffer"].at[pi_, si_, idx].set(rec, mode="drop"),
            strobe=c["strobe"],
            wind=wind,
            wmax=jnp.maximum(c["wmax"], wind),
        )
        if max_strobe > 0:
            k0 = jnp.floor((t - t0) / strobe_period)
            k1 = jnp.floor((t + dt - t0) / strobe_period)
            hit = k1 > k0
            sk = (k1 * strobe_period - (t - t0)) / dt
            ys = y[:, :dim] + sk * (y1 - y)[:, :dim]
            kk = jnp.where(hit & (k1 <= max_strobe), k1 - 1, max_strobe).astype(jnp.int32)
            out["strobe"] = c["strobe"].at[jnp.arange(P), kk].set(ys, mode="drop")
        return out

    def chunk(ci, c):
        dW, H = chunk_noise(keys, ci, chunk_len, m, dt)
        i = ci * chunk_len + jnp.arange(chunk_len)

        def dynamics(yc, xs):
            y, alive = yc
            k, dWk, Hk = xs
            y1 = scheme.step(model, t0 + k * dt, y, dt, dWk, Hk, args)
            alive = alive & jnp.all(jnp.isfinite(y1), axis=1)
            y1 = jnp.where(alive[:, None], y1, y)  # freeze a diverged path (reported, not used)
            return (y1, alive), (y1, alive)

        # The states first, in a loop that holds nothing else (the bookkeeping of every step
        # inside it was ~3/4 of the run time on small ensembles) ...
        (y_end, alive_end), (Y1, A1) = jax.lax.scan(dynamics, (c["y"], c["alive"]), (i, dW, H))
        Y0 = jnp.concatenate([c["y"][None], Y1[:-1]])
        G1 = jax.vmap(gvals)(Y1[:, :, :dim])  # (L, P, S)
        G0 = jnp.concatenate([c["g"][None], G1[:-1]])
        # ... then the bookkeeping, only at the steps where some section function changes sign
        # (or a strobe time falls): elsewhere nothing is counted and only the re-arming
        # changes, a running "or", read from cumulative counts.
        busy = jnp.any((G0 < 0) != (G1 < 0), axis=(1, 2))
        if max_strobe > 0:
            tk = t0 + i * dt
            busy = busy | (
                jnp.floor((tk + dt - t0) / strobe_period) > jnp.floor((tk - t0) / strobe_period)
            )
        arms = jnp.concatenate(
            [jnp.zeros((1, P, S), jnp.int32), jnp.cumsum(G1 < -rearm, axis=0, dtype=jnp.int32)]
        )  # arms[k]: re-arming steps among 0 .. k-1
        steps = jnp.nonzero(busy, size=chunk_len, fill_value=chunk_len)[0]
        # Everything the loop reads is taken before it and nothing of it after: an array used
        # on both sides of a while loop is copied into it on every iteration.
        g_end, arms_end = G1[-1], arms[-1]

        def one(j, st):
            cc, base = st  # base: re-arming count up to just after the last step done
            k = steps[j]
            cc = dict(cc, armed=cc["armed"] | (arms[k] > base), g=G0[k])
            return bookkeep(cc, t0 + i[k] * dt, Y0[k], Y1[k], A1[k], G1[k]), arms[k + 1]

        c, base = jax.lax.fori_loop(0, jnp.sum(busy), one, (c, arms[0]))
        return dict(c, y=y_end, g=g_end, alive=alive_end, armed=c["armed"] | (arms_end > base))

    # A traced number of chunks: runs of any length share one compilation.
    c = jax.lax.fori_loop(0, num_chunks, chunk, carry0)
    return EngineOutput(
        y=c["y"],
        alive=c["alive"],
        count=c["count"],
        total=c["total"],
        total_sq=c["total_sq"],
        ncross=c["ncross"],
        first=c["first"],
        buffer=c["buffer"],
        strobe=c["strobe"],
    )


def run_engine_on(place, *engine_args) -> EngineOutput:
    """`run_engine(*engine_args)` with the paths sharded across ``place``'s devices (``None``:
    one device).

    Paths are independent and each one's noise comes from its own key, so every device runs
    the engine on its slice with no communication and the result is bit-for-bit the
    one-device result.
    """
    if place is None:
        return run_engine(*engine_args)
    model, sections, scheme, y0, keys, *traced, chunk_len, max_store, max_strobe = engine_args
    rep = (model, sections, scheme, *traced)
    return _sharded_engine(place, (y0, keys), rep, chunk_len, max_store, max_strobe)


@exported_jit
@no_host_checks
def run_engine_from_key(
    place, model, sections, scheme, key, y0, traced, num_paths, chunk_len, max_store, max_strobe
) -> EngineOutput:
    """`run_engine_on` of the paths `start_states` makes from ``key`` and the oscillator states
    ``y0`` (one row per path, padding included), cut to the first ``num_paths`` paths: one
    stored kernel from the key to the statistics (no eager ops, no host-side re-sharding)."""
    keys, y = start_states(model, key, y0)
    if place is None:
        out = run_engine(
            model, sections, scheme, y, keys, *traced, chunk_len, max_store, max_strobe
        )
    else:
        out = _engine_shards(
            place, (y, keys), (model, sections, scheme, *traced), chunk_len, max_store, max_strobe
        )
    return jax.tree_util.tree_map(lambda a: a[:num_paths], out)


def _engine_shards(place, batched, rep, chunk_len, max_store, max_strobe):
    def fn(b, r):
        model, sections, scheme, *traced = r
        return run_engine(model, sections, scheme, *b, *traced, chunk_len, max_store, max_strobe)

    return shard_batch(fn, batched, rep, place=place)


@exported_jit
@no_host_checks
def _sharded_engine(place, batched, rep, chunk_len, max_store, max_strobe):
    return _engine_shards(place, batched, rep, chunk_len, max_store, max_strobe)


@exported_jit
@no_host_checks
def run_paths(
    model, scheme, y0, keys, dt, t0, args, num_steps: int, chunk_len: int, save_every: int
):
    """Like ``run_engine`` without sections, saving the ensemble every ``save_every`` steps
    (``num_steps`` a multiple of it): returns ``(ts, ys)`` with ``ys`` of shape ``(P,
    num_steps // save_every + 1, n_ext)`` (including ``t0``).

    The noise comes in chunks of ``chunk_len`` steps exactly as in `run_engine` (chunk ``c``
    from ``fold_in(keys[p], c)``), whatever ``save_every`` is: with the engine's chunk length
    a path here is the path `return_times` follows for the same key.
    """
    m = model.noise_dim
    num_chunks = -(-num_steps // chunk_len)
    # Saves per chunk are at most this many; slot j of chunk c holds global save number
    # (c * chunk_len) // save_every + 1 + j when that falls in the chunk (known statically).
    slots = -(-chunk_len // save_every) + 1

    def chunk(y, ci):
        dW, H = chunk_noise(keys, ci, chunk_len, m, dt)
        n0 = ci * chunk_len
        first = n0 // save_every + 1  # the first save number at or after step n0 + 1

        def step(c, xs):
            y, buf = c
            j, dWj, Hj = xs
            y1 = scheme.step(model, t0 + (n0 + j) * dt, y, dt, dWj, Hj, args)
            n = n0 + j + 1
            slot = jnp.clip(n // save_every - first, 0, slots - 1)
            keep = jnp.where(n % save_every == 0, y1, buf[slot])
            return (y1, jax.lax.dynamic_update_index_in_dim(buf, keep, slot, 0)), None

        buf0 = jnp.zeros((slots, *y.shape), y.dtype)
        (y, buf), _ = jax.lax.scan(step, (y, buf0), (jnp.arange(chunk_len), dW, H))
        return y, buf

    _, bufs = jax.lax.scan(chunk, y0, jnp.arange(num_chunks))  # (C, slots, P, n_ext)
    saves = np.arange(1, num_steps // save_every + 1)
    c = (saves * save_every - 1) // chunk_len
    where = c * slots + saves - ((c * chunk_len) // save_every + 1)
    ys = bufs.reshape(-1, *y0.shape)[where]
    ys = jnp.concatenate([y0[None], ys], 0)
    ts = t0 + dt * save_every * jnp.arange(ys.shape[0])
    return ts, jnp.moveaxis(ys, 0, 1)

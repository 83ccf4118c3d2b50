"""The JAX reference of issue 4's update benchmark, for measuring side by side with
`bench_updates` on the same machine (`make bench-jax`).

Same work as `src/bin/bench_updates.rs`: table A.6 sizes (ReLU 2x256, batch 256, Adam 3e-4,
tau 5e-3), obs 8, act 2, one jitted function per update, random batches drawn outside the
timed region. Prints JSON lines with the keys of `bench_updates`, plus "impl": "jax":
  sac_update        SAC: two Q's with double-min targets, tanh-Gaussian actor, automatic
                    temperature (target entropy -|A|), Polyak targets
  rpbbac_l8_update  RP-BBAC, L = 8 vmapped members: critic regression to own targets plus
                    sigma^2 lambda ||psi - anchor||^2 (eq. 3.23), member actors on own critics
                    (eq. 3.25), behavioural actor on the ensemble mean with temperature (3.26),
                    Polyak targets (3.24)
  mlp_step          one Adam step of a 10-256-256-1 MLP on a squared error, batch 256
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
import optax

OBS, ACT, HID, BATCH = 8, 2, 256, 256
GAMMA, TAU, LR = 0.99, 5e-3, 3e-4


def mlp_init(key, sizes):
    params = []
    for k, (i, o) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
        lim = (6.0 / (i + o)) ** 0.5
        params.append((jax.random.uniform(k, (i, o), minval=-lim, maxval=lim), jnp.zeros(o)))
    return params


def mlp(params, x):
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


def actor_sample(params, obs, key):
    out = mlp(params, obs)
    mean, log_std = out[..., :ACT], jnp.clip(out[..., ACT:], -20.0, 2.0)
    std = jnp.exp(log_std)
    eps = jax.random.normal(key, mean.shape)
    u = mean + std * eps
    a = jnp.tanh(u)
    logp = (-0.5 * eps**2 - log_std - 0.5 * jnp.log(2 * jnp.pi)).sum(-1)
    logp -= (2 * (jnp.log(2.0) - u - jax.nn.softplus(-2 * u))).sum(-1)
    return a, logp


def batch(key):
    k = jax.random.split(key, 4)
    return (
        jax.random.normal(k[0], (BATCH, OBS)),
        jax.random.uniform(k[1], (BATCH, ACT), minval=-1, maxval=1),
        jax.random.normal(k[2], (BATCH,)),
        jax.random.normal(k[3], (BATCH, OBS)),
    )


def sac():
    key = jax.random.PRNGKey(0)
    ka, k1, k2 = jax.random.split(key, 3)
    actor = mlp_init(ka, [OBS, HID, HID, 2 * ACT])
    q = (mlp_init(k1, [OBS + ACT, HID, HID, 1]), mlp_init(k2, [OBS + ACT, HID, HID, 1]))
    state = dict(actor=actor, q=q, qt=q, log_alpha=jnp.zeros(()))
    opt = optax.adam(LR)
    opts = dict(actor=opt.init(actor), q=opt.init(q), log_alpha=opt.init(jnp.zeros(())))

    def qmin(qp, s, a):
        x = jnp.concatenate([s, a], -1)
        return jnp.minimum(mlp(qp[0], x), mlp(qp[1], x))[:, 0]

    @jax.jit
    def update(state, opts, b, key):
        s, a, r, s2 = b
        k1, k2 = jax.random.split(key)
        alpha = jnp.exp(state["log_alpha"])
        a2, logp2 = actor_sample(state["actor"], s2, k1)
        y = jax.lax.stop_gradient(r + GAMMA * (qmin(state["qt"], s2, a2) - alpha * logp2))

        def critic_loss(qp):
            x = jnp.concatenate([s, a], -1)
            return sum(((mlp(p, x)[:, 0] - y) ** 2).mean() for p in qp)

        def actor_loss(ap):
            an, logp = actor_sample(ap, s, k2)
            return (alpha * logp - qmin(state["q"], s, an)).mean(), logp

        gq = jax.grad(critic_loss)(state["q"])
        (_, logp), ga = jax.value_and_grad(actor_loss, has_aux=True)(state["actor"])
        gl = jax.grad(lambda la: -(la * jax.lax.stop_gradient(logp - ACT)).mean())(state["log_alpha"])
        new, nopts = dict(state), dict(opts)
        for name, g in (("q", gq), ("actor", ga), ("log_alpha", gl)):
            upd, nopts[name] = opt.update(g, opts[name], state[name])
            new[name] = optax.apply_updates(state[name], upd)
        new["qt"] = jax.tree.map(lambda t, p: (1 - TAU) * t + TAU * p, state["qt"], new["q"])
        return new, nopts

    return state, opts, update


def rpbbac(members=8, reg=100.0**2 * 3e-5):
    key = jax.random.PRNGKey(0)
    kc, ka, kb, kp = jax.random.split(key, 4)
    stack = lambda f, k: jax.vmap(f)(jax.random.split(k, members))
    critic = stack(lambda k: mlp_init(k, [OBS + ACT, HID, HID, 1]), kc)
    anchor = stack(lambda k: mlp_init(k, [OBS + ACT, HID, HID, 1]), kp)
    actors = stack(lambda k: mlp_init(k, [OBS, HID, HID, 2 * ACT]), ka)
    behaviour = mlp_init(kb, [OBS, HID, HID, 2 * ACT])
    state = dict(critic=critic, target=critic, actors=actors, behaviour=behaviour, log_alpha=jnp.zeros(()))
    opt = optax.adam(LR)
    opts = {k: opt.init(state[k]) for k in ("critic", "actors", "behaviour", "log_alpha")}

    @jax.jit
    def update(state, opts, b, key):
        s, a, r, s2 = b
        k1, k2, k3 = jax.random.split(key, 3)
        sa = jnp.concatenate([s, a], -1)

        def member_target(tp, ap, k):
            a2, _ = actor_sample(ap, s2, k)
            return r + GAMMA * mlp(tp, jnp.concatenate([s2, a2], -1))[:, 0]

        y = jax.vmap(member_target)(state["target"], state["actors"], jax.random.split(k1, members))
        y = jax.lax.stop_gradient(y)

        def critic_loss(cp):
            q = jax.vmap(lambda p: mlp(p, sa)[:, 0])(cp)
            sq = sum(((x - z) ** 2).sum() for x, z in zip(jax.tree.leaves(cp), jax.tree.leaves(anchor)))
            return 0.5 * ((q - y) ** 2).mean(1).sum() + 0.5 * reg * sq

        def actors_loss(ap):
            def one(p, cp, k):
                an, _ = actor_sample(p, s, k)
                return -mlp(cp, jnp.concatenate([s, an], -1)).mean()

            return jax.vmap(one)(ap, state["critic"], jax.random.split(k2, members)).sum()

        alpha = jnp.exp(state["log_alpha"])

        def behaviour_loss(bp):
            an, logp = actor_sample(bp, s, k3)
            x = jnp.concatenate([s, an], -1)
            qm = jax.vmap(lambda p: mlp(p, x)[:, 0])(state["critic"]).mean(0)
            return (alpha * logp - qm).mean(), logp

        g = {"critic": jax.grad(critic_loss)(state["critic"]), "actors": jax.grad(actors_loss)(state["actors"])}
        (_, logp), g["behaviour"] = jax.value_and_grad(behaviour_loss, has_aux=True)(state["behaviour"])
        g["log_alpha"] = jax.grad(lambda la: -(la * jax.lax.stop_gradient(logp - ACT)).mean())(state["log_alpha"])
        new, nopts = dict(state), dict(opts)
        for name, gr in g.items():
            upd, nopts[name] = opt.update(gr, opts[name], state[name])
            new[name] = optax.apply_updates(state[name], upd)
        new["target"] = jax.tree.map(lambda t, p: (1 - TAU) * t + TAU * p, state["target"], new["critic"])
        return new, nopts

    return state, opts, update


def mlp_step():
    params = mlp_init(jax.random.PRNGKey(0), [10, HID, HID, 1])
    opt = optax.adam(LR)
    st = opt.init(params)

    @jax.jit
    def update(params, st, b, key):
        s, a, r, _ = b
        x = jnp.concatenate([s, a], -1)
        g = jax.grad(lambda p: ((mlp(p, x)[:, 0] - r) ** 2).mean())(params)
        upd, st = opt.update(g, st, params)
        return optax.apply_updates(params, upd), st

    return params, st, update


def pass_flop(widths):
    return sum(2.0 * BATCH * i * o for i, o in zip(widths[:-1], widths[1:]))


def train_flop(widths):
    """A training step on data: forward, weight gradients, input gradients below layer one."""
    return 3 * pass_flop(widths) - pass_flop(widths[:2])


def gflop_per_update(name):
    """Matrix-product FLOPs per update, as `update_flop` (src/bin/common/bench.rs) counts them."""
    a, c = [OBS, HID, HID, 2 * ACT], [OBS + ACT, HID, HID, 1]
    pa, pc = pass_flop(a), pass_flop(c)
    critic_step = train_flop(c)

    def actor_step(critics):
        return train_flop(a) + critics * 2 * pc

    if name == "sac_update":
        flop = pa + 2 * pc + 2 * critic_step + actor_step(2)
    elif name == "rpbbac_l8_update":
        flop = 8 * (pa + pc + critic_step + actor_step(1)) + actor_step(8)
    else:
        flop = train_flop([10, HID, HID, 1])
    return flop / 1e9


def measure(name, make, secs):
    state, opts, update = make()
    key = jax.random.PRNGKey(1)
    batches = [batch(k) for k in jax.random.split(key, 64)]
    keys = list(jax.random.split(jax.random.PRNGKey(2), 64))
    for i in range(3):  # compile and warm up
        state, opts = update(state, opts, batches[i], keys[i])
    jax.block_until_ready(state)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < secs:
        state, opts = update(state, opts, batches[n % 64], keys[n % 64])
        n += 1
        if n % 16 == 0:
            jax.block_until_ready(state)
    jax.block_until_ready(state)
    rate = n / (time.perf_counter() - start)
    g = gflop_per_update(name)
    out = {"name": name, "value": round(rate, 2), "unit": "updates/s", "impl": "jax", "jax": jax.__version__,
           "gflop_per_update": g, "gflops": rate * g}
    print(json.dumps(out), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--secs", type=float, default=5.0, help="seconds per benchmark (after warm-up)")
    p.add_argument("--only", choices=["sac_update", "rpbbac_l8_update", "mlp_step"], help="run one benchmark")
    args = p.parse_args()
    if args.secs <= 0:
        p.error("--secs must be > 0")
    for name, make in (("sac_update", sac), ("rpbbac_l8_update", rpbbac), ("mlp_step", mlp_step)):
        if args.only in (None, name):
            measure(name, make, args.secs)


if __name__ == "__main__":
    main()

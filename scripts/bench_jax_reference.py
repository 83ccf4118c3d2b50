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
  apes_transfer_update
                    issue 12's APES transfer update at the sizes of table B.2 (the work of
                    `src/apes/transfer.rs`, variant h1): 128 whole episodes of 30 steps,
                    (512, 512) ReLU nets, πH on the task id and 24 history slots, the prior πH0
                    on a fixed-mask 20-slot history, 10 latents, πL on (s, one-hot z) for all
                    10 latents at every state, one action per latent, double-Q target critics
                    on every latent's action and on the taken one, Retrace (λ 0.99, traces
                    clipped to [0, 1]) as a reverse scan, both critics on the targets, the πH
                    step with closed-form KLs to πH0 and the uniform, Polyak 6e-4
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


MLP_STEP = [10, 256, 256, 1]  # fixed, as bench_updates' mlp_step: --hidden does not change it


def mlp_step():
    params = mlp_init(jax.random.PRNGKey(0), MLP_STEP)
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


# APES sizes (table B.2, CorridorMaze Nc = 2: runs/apes/corridor_sparse2.toml)
EP, STEPS, K, HIDDEN = 128, 30, 10, 512
OBS_A, ACT_A, HIGH_IN, LOW_IN, PRIOR_IN = 8, 1, 4 + 24 * 5, 4, 20 * 5
Q_LR, PI_LR, BETA0, BETA_U, POLYAK, LAMBDA = 3e-6, 3e-4, 1e-2, 1e-2, 6e-4, 0.99


def apes_batch(key):
    """128 episodes of 30 steps: inputs at the 31 states of each, actions in [0, 1]."""
    n1, n = EP * (STEPS + 1), EP * STEPS
    k = jax.random.split(key, 6)
    return (
        jax.random.normal(k[0], (n1, HIGH_IN)),
        jax.random.normal(k[1], (n1, LOW_IN)),
        jax.random.normal(k[2], (n1, PRIOR_IN)),
        jax.random.uniform(k[3], (n, ACT_A), minval=0.01, maxval=0.99),
        (jax.random.uniform(k[4], (n,)) < 0.02).astype(jnp.float32),
        jax.random.normal(k[5], (n,)) * 0.1,
    )


def apes():
    key = jax.random.PRNGKey(0)
    kh, kl, k0, k1, k2 = jax.random.split(key, 5)
    h = [HIDDEN, HIDDEN]
    high = mlp_init(kh, [HIGH_IN, *h, K])
    low = mlp_init(kl, [LOW_IN + K, *h, 2 * ACT_A])  # frozen
    prior = mlp_init(k0, [PRIOR_IN, *h, K])  # frozen
    mask = jnp.zeros(PRIOR_IN).at[-5:].set(1.0)  # H1: the newest slot
    q = (mlp_init(k1, [HIGH_IN + ACT_A, *h, 1]), mlp_init(k2, [HIGH_IN + ACT_A, *h, 1]))
    state = dict(high=high, q=q, qt=q)
    opt_q, opt_pi = optax.adam(Q_LR, eps=1e-8), optax.adam(PI_LR, eps=1e-8)
    opts = dict(high=opt_pi.init(high), q=opt_q.init(q))
    n1 = EP * (STEPS + 1)
    steps = lambda v: v.reshape(EP, STEPS + 1, *v.shape[1:])[:, :STEPS].reshape(EP * STEPS, *v.shape[1:])
    nexts = lambda v: v.reshape(EP, STEPS + 1, *v.shape[1:])[:, 1:].reshape(EP * STEPS, *v.shape[1:])

    def qmin(qp, x):
        return jnp.minimum(mlp(qp[0], x), mlp(qp[1], x))[:, 0]

    def log_density(u, mean, log_std):  # tanh-Gaussian on [0, 1] at pre-squash u, summed over a
        z = (u - mean) / jnp.exp(log_std)
        normal = -0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi)
        return (normal - 2 * (jnp.log(2.0) - u - jax.nn.softplus(-2 * u)) - jnp.log(0.5)).sum(-1)

    @jax.jit
    def update(state, opts, b, key):
        x, s, xp, act, r, log_b = b
        # πL for all K latents at every state (frozen)
        one_hot = jnp.tile(jnp.eye(K), (n1, 1))
        out = mlp(low, jnp.concatenate([jnp.repeat(s, K, 0), one_hot], -1))
        mean = out[:, :ACT_A]
        log_std = (jnp.tanh(out[:, ACT_A:]) + 1) * 0.5 * (2.0 - -5.0) - 5.0
        u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        a_z = 0.5 * (jnp.tanh(u) + 1)
        q_z = qmin(state["qt"], jnp.concatenate([jnp.repeat(x, K, 0), a_z], -1)).reshape(n1, K)
        q_taken = qmin(state["qt"], jnp.concatenate([steps(x), act], -1))
        log_p = jax.nn.log_softmax(mlp(state["high"], x))
        v = (jnp.exp(log_p) * q_z).sum(-1)
        # log π(a_t|x_t): the mixture over latents, from the same πL pass
        u_t = jnp.arctanh(jnp.clip(2 * act - 1, -1 + 1e-6, 1 - 1e-6))
        mean_t = steps(mean.reshape(n1, K, ACT_A))
        log_std_t = steps(log_std.reshape(n1, K, ACT_A))
        log_pi = jax.scipy.special.logsumexp(steps(log_p) + log_density(u_t[:, None, :], mean_t, log_std_t), -1)
        # Retrace over each episode, a reverse scan; the time limit bootstraps the last step
        rs = lambda v: v.reshape(EP, STEPS).T
        c = LAMBDA * jnp.minimum(1.0, jnp.exp(rs(log_pi - log_b)))
        v_next, qt, rr = rs(nexts(v)), rs(q_taken), rs(r)

        def back(carry, i):
            q_next, c_next, qt_next = carry
            y = rr[i] + GAMMA * (v_next[i] + c_next * (q_next - qt_next))
            return (y, c[i], qt[i]), y

        zeros = jnp.zeros(EP)
        _, ys = jax.lax.scan(back, (zeros, zeros, zeros), jnp.arange(STEPS), reverse=True)
        y = jax.lax.stop_gradient(ys.T.reshape(-1))
        xa = jnp.concatenate([steps(x), act], -1)

        def critic_loss(qp):
            return 0.5 * sum(((mlp(p, xa)[:, 0] - y) ** 2).mean() for p in qp)

        log_p0 = jax.nn.log_softmax(mlp(prior, xp * mask))
        q_const = jax.lax.stop_gradient(q_z)

        def policy_loss(hp):  # eq. 4.4 with the bound of eq. 4.3 at z
            lp = jax.nn.log_softmax(mlp(hp, x))
            p = jnp.exp(lp)
            kl0 = (p * (lp - log_p0)).sum(-1)
            klu = (p * (lp + jnp.log(K))).sum(-1)
            per = (p * -q_const).sum(-1) + BETA0 * kl0 + BETA_U * klu
            return steps(per).mean()

        gq = jax.grad(critic_loss)(state["q"])
        gh = jax.grad(policy_loss)(state["high"])
        new, nopts = dict(state), dict(opts)
        upd, nopts["q"] = opt_q.update(gq, opts["q"], state["q"])
        new["q"] = optax.apply_updates(state["q"], upd)
        upd, nopts["high"] = opt_pi.update(gh, opts["high"], state["high"])
        new["high"] = optax.apply_updates(state["high"], upd)
        new["qt"] = jax.tree.map(lambda t, p: (1 - POLYAK) * t + POLYAK * p, state["qt"], new["q"])
        return new, nopts

    return state, opts, update


def pass_flop(widths, batch=BATCH):
    return sum(2.0 * batch * i * o for i, o in zip(widths[:-1], widths[1:]))


def train_flop(widths, batch=BATCH):
    """A training step on data: forward, weight gradients, input gradients below layer one."""
    return 3 * pass_flop(widths, batch) - pass_flop(widths[:2], batch)


def gflop_per_update(name):
    """Matrix-product FLOPs per update, as `update_flop` (src/bin/common/bench.rs) counts them."""
    a, c = [OBS, HID, HID, 2 * ACT], [OBS + ACT, HID, HID, 1]
    pa, pc = pass_flop(a), pass_flop(c)
    critic_step = train_flop(c)

    def actor_step(critics):
        return train_flop(a) + critics * 2 * pc

    if name == "apes_transfer_update":
        n1, n, h = EP * (STEPS + 1), EP * STEPS, [HIDDEN, HIDDEN]
        critic = [HIGH_IN + ACT_A, *h, 1]
        flop = (
            pass_flop([LOW_IN + K, *h, 2 * ACT_A], n1 * K)  # πL, all latents
            + 2 * pass_flop(critic, n1 * K)  # target critics on every latent's action
            + 2 * pass_flop(critic, n)  # and on the taken one
            + 2 * train_flop(critic, n)  # the critic step
            + pass_flop([PRIOR_IN, *h, K], n1)  # πH0
            + pass_flop([HIGH_IN, *h, K], n1)  # πH for V'
            + train_flop([HIGH_IN, *h, K], n1)  # the πH step
        )
    elif name == "sac_update":
        flop = pa + 2 * pc + 2 * critic_step + actor_step(2)
    elif name == "rpbbac_l8_update":
        flop = 8 * (pa + pc + critic_step + actor_step(1)) + actor_step(8)
    else:
        flop = train_flop(MLP_STEP)
    return flop / 1e9


def measure(name, make, secs):
    state, opts, update = make()
    key = jax.random.PRNGKey(1)
    draw = apes_batch if name == "apes_transfer_update" else batch
    batches = [draw(k) for k in jax.random.split(key, 8 if draw is apes_batch else 64)]
    keys = list(jax.random.split(jax.random.PRNGKey(2), 64))
    for i in range(3):  # compile and warm up
        state, opts = update(state, opts, batches[i], keys[i])
    jax.block_until_ready(state)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < secs:
        state, opts = update(state, opts, batches[n % len(batches)], keys[n % 64])
        n += 1
        if n % 16 == 0:
            jax.block_until_ready(state)
    jax.block_until_ready(state)
    rate = n / (time.perf_counter() - start)
    g = gflop_per_update(name)
    out = {"name": name, "value": round(rate, 2), "unit": "updates/s", "impl": "jax", "jax": jax.__version__,
           "gflop_per_update": g, "gflops": rate * g,
           "hidden": MLP_STEP[1] if name == "mlp_step" else HID}
    print(json.dumps(out), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--secs", type=float, default=5.0, help="seconds per benchmark (after warm-up)")
    names = (("sac_update", sac), ("rpbbac_l8_update", rpbbac), ("apes_transfer_update", apes), ("mlp_step", mlp_step))
    p.add_argument("--only", choices=[n for n, _ in names], help="run one benchmark")
    p.add_argument("--hidden", type=int, default=256,
                   help="hidden units per layer of the SAC and RP-BBAC networks (table A.6: 256)")
    args = p.parse_args()
    if args.secs <= 0:
        p.error("--secs must be > 0")
    if args.hidden <= 0:
        p.error("--hidden must be > 0")
    global HID
    HID = args.hidden
    for name, make in names:
        if args.only in (None, name):
            measure(name, make, args.secs)


if __name__ == "__main__":
    main()

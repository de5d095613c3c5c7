"""Clone the planner with a 9-way move head (stay or one of 8 directions at full speed; cross-entropy) and a
continuous power, with or without a visit map (the 5 x 5 explore cells around each UAV, 1/sqrt(1 + visits),
read from the env's grid, which every UAV could count from its own observations): does taking the mode of
the planner's moves instead of their mean keep its exploration? BC + DAgger, decentralised MLP students,
evaluated on `tirelay eval`'s 256 worlds against the heuristic (paired). Cited in docs/planner.md.

    python docs/benchmarks/clone_heads.py mem 3 256      # visit map, 3 rounds, 256 pretraining worlds
    python docs/benchmarks/clone_heads.py nomem 3 256    # the map zeroed
"""
import math, sys, time, torch
from tirelay import RelayConfig, RelayEnv
from tirelay.planner import PlannerPolicy
from tirelay.policies import HeuristicPolicy
from tirelay.train.networks.features import ObsFeatures
from tirelay.train.networks.shield import orbit_moves, shield_moves
torch.manual_seed(0); torch.set_num_threads(1)
cfg = RelayConfig(); N, A, C = cfg.n_uavs, cfg.act_dim, cfg.explore_cells
feat = ObsFeatures("rich", cfg); R = 2
MAXM = cfg.move_max  # action units (the env scales by uav_speed_scale)
ANG = torch.arange(8) * (2 * math.pi / 8)
DIRS = torch.cat([torch.zeros(1, 2), torch.stack([torch.cos(ANG), torch.sin(ANG)], 1)])  # (9, 2)
def memory(env):
    ex = env.explore.to(torch.float32); W = ex.shape[0]
    pad = torch.zeros(W, C + 2 * R, C + 2 * R); pad[:, R:R + C, R:R + C] = 1.0 / torch.sqrt(ex + 1.0)
    cell = (env.uav_pos.to(torch.float32) * C).floor().long().clamp(0, C - 1)
    return torch.stack([pad[torch.arange(W)[:, None], cell[..., 0] + R + dx, cell[..., 1] + R + dy]
                        for dx in range(-R, R + 1) for dy in range(-R, R + 1)], -1)
def inputs(env, use_mem):
    m = memory(env)
    return torch.cat([feat.flat(env.obs.to(torch.float32)), m if use_mem else torch.zeros_like(m)], -1)
def make_net(d):
    return torch.nn.Sequential(torch.nn.Linear(d, 256), torch.nn.Tanh(), torch.nn.Linear(256, 256), torch.nn.Tanh(), torch.nn.Linear(256, 10))
p_lo, p_span = cfg.power_min_dbm, cfg.power_max_dbm - cfg.power_min_dbm
def labels(a):
    mv = a[..., :2]; r = mv.norm(dim=-1)
    ang = torch.atan2(mv[..., 1], mv[..., 0]) % (2 * math.pi)
    cls = 1 + (torch.round(ang / (2 * math.pi / 8)).long() % 8)
    cls = torch.where(r < 0.5 * MAXM, torch.zeros_like(cls), cls)
    return cls, (a[..., 2] - p_lo) / p_span
def act_of(net, env, use_mem):
    out = net(inputs(env, use_mem))
    cls = out[..., :9].argmax(-1)
    a = torch.zeros(env.num_worlds, N, A)
    a[..., :2] = DIRS[cls] * MAXM
    a[..., 2] = p_lo + out[..., 9].clamp(0, 1) * p_span
    a = orbit_moves(env.obs, a, cfg)
    return shield_moves(env.obs, a, cfg)
def rollout(W, seed, teacher, net, use_mem):
    env = RelayEnv(cfg, W, seed=seed); X, Yc, Yp = [], [], []
    for t in range(cfg.max_steps):
        a_t = teacher(env); c, p = labels(a_t)
        X.append(inputs(env, use_mem)); Yc.append(c); Yp.append(p)
        with torch.no_grad():
            a = a_t if net is None else act_of(net, env, use_mem)
        env.step(a)
    return (torch.cat([x.reshape(-1, x.shape[-1]) for x in X]), torch.cat([y.reshape(-1) for y in Yc]),
            torch.cat([y.reshape(-1) for y in Yp]))
def fit(net, X, Yc, Yp, epochs=30):
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for e in range(epochs):
        for mb in torch.randperm(len(X)).split(4096):
            out = net(X[mb])
            loss = torch.nn.functional.cross_entropy(out[:, :9], Yc[mb]) + ((out[:, 9] - Yp[mb]) ** 2).mean() * 10
            opt.zero_grad(); loss.backward(); opt.step()
    return float(loss.detach())
def evaluate(policy, W=256):
    env = RelayEnv(cfg, W, seed=1000003); ret = torch.zeros(W); ex = torch.zeros(W)
    for t in range(cfg.max_steps):
        with torch.no_grad():
            r = env.step(policy(env))
        ret += r.reward; ex += r.info["r_explore"]
    return ret, ex / cfg.max_steps
use_mem = sys.argv[1] == "mem"; rounds = int(sys.argv[2]); W = int(sys.argv[3])
t0 = time.time()
hret, hex_ = evaluate(HeuristicPolicy(cfg))
# the teacher's own actions through the same 9-way quantisation: what a perfect clone of this head could reach
tq = PlannerPolicy(cfg, seed=5, candidates=8, horizon=10)
def quantised(env):
    a = tq(env); c, p = labels(a); q = torch.zeros_like(a); q[..., :2] = DIRS[c] * MAXM; q[..., 2] = a[..., 2]
    return shield_moves(env.obs, orbit_moves(env.obs, q, cfg), cfg)
if use_mem:
    qret, qex = evaluate(quantised); g = (qret - hret) / hret.mean()
    print(f"quantised planner: {float(qret.mean()):.1f} gain {100*float(g.mean()):+.2f}% r_explore {float(qex.mean()):.3f}", flush=True)
net = make_net(inputs(RelayEnv(cfg, 1, seed=0), use_mem).shape[-1])
data = []
for r in range(rounds):
    teacher = PlannerPolicy(cfg, seed=3_000_017 + r, candidates=8, horizon=10)
    data.append(rollout(W, 3_000_017 + 7919 * r, teacher, None if r == 0 else net, use_mem))
    loss = fit(net, *[torch.cat([d[k] for d in data]) for k in range(3)])
    ret, ex = evaluate(lambda env: act_of(net, env, use_mem)); g = (ret - hret) / hret.mean()
    print(f"mem={use_mem} round {r}: loss {loss:.3f} return {float(ret.mean()):.1f} (heuristic {float(hret.mean()):.1f}) "
          f"gain {100*float(g.mean()):+.2f}% ± {196*float(g.std()/math.sqrt(len(g))):.2f}  r_explore {float(ex.mean()):.3f} (heur {float(hex_.mean()):.3f})  {time.time()-t0:.0f}s", flush=True)

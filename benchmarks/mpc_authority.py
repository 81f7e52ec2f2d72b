"""6-motor actuation authority: every constant bang-bang input (each motor +-1 or 0: 3^6 = 729) for
1.5 s from the settled rest pose (seed 0); which directions does the CoM end up displaced to?"""
import itertools, numpy as np, gymnasium as gym, tensegrity_gym, sys
env_id = sys.argv[1] if len(sys.argv) > 1 else "Tensegrity/SixBarUnderactuated-v0"
env = gym.make(env_id, heading=0.0)
nu = env.action_space.shape[0]
res = []
for combo in itertools.product((-1.0, 0.0, 1.0), repeat=nu):
    env.reset(seed=0)
    u = env.unwrapped
    c0 = u.data.subtree_com[0].copy() if hasattr(u, "data") else None
    info = None
    for _ in range(150):
        _, _, term, _, info = env.step(np.array(combo, np.float32))
        if term: break
    res.append((combo, info["com_position"][:2] - c0[:2], info["com_height"] / u.rest_com_height))
d = np.array([r[1] for r in res]); h = np.array([r[2] for r in res])
dist = np.linalg.norm(d, axis=1)
ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360
tipped = dist > 0.10
print(f"{env_id}: {len(res)} constant inputs, 1.5 s; CoM moved > 10 cm in {tipped.sum()} (min height ratio of those {h[tipped].min() if tipped.any() else float('nan'):.2f})")  # noqa: E501
bins = np.histogram(ang[tipped], bins=8, range=(0, 360))[0]
print("tipped directions, 45-deg bins from 0:", bins.tolist())
print("distinct tip directions (deg, rounded 10):", sorted(set((np.round(ang[tipped] / 10) * 10 % 360).astype(int).tolist())))  # noqa: E501
print("max displacement per 45-deg bin (m):", [round(float(dist[(ang >= 45*i) & (ang < 45*(i+1))].max()), 3) if ((ang >= 45*i) & (ang < 45*(i+1))).any() else 0 for i in range(8)])  # noqa: E501

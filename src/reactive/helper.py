"""s2sim <-> highway-env bridge (embedded by src/reactive/mod.rs through pyo3).

Frames: everything returned here is still in highway-env's frame (y pointing *right*, heading clockwise);
the Rust side mirrors y and heading. The ego is driven from outside: its `act` is a no-op and its `step`
applies the pose and speed that s2sim's tracker + bicycle model produced for this 0.1 s step, so
IDM/MOBIL vehicles react to the motion s2sim simulated.
"""
import math
import warnings

warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", module="gymnasium")

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)

gym.logger.min_level = 40  # no deprecation banners on stderr

ENV_IDS = {
    "highway": "highway-v0",
    "merge": "merge-generic-v0",
    "roundabout": "roundabout-generic-v0",
    "intersection": "intersection-v0",
}


def _config(name, density):
    cfg = {"simulation_frequency": 10, "policy_frequency": 10, "duration": 10_000,
           "offroad_terminal": False, "observation": {"type": "Kinematics"}}
    if name == "highway":
        cfg.update({"vehicles_count": max(1, round(20 * density)), "vehicles_density": density, "lanes_count": 4})
    elif name == "merge":
        cfg.update({"vehicles_count": max(1, round(4 * density))})
    elif name == "roundabout":
        cfg.update({"vehicles_count": max(1, round(5 * density))})
    elif name == "intersection":
        cfg.update({"initial_vehicle_count": max(1, round(10 * density)),
                    "spawn_probability": min(1.0, 0.6 * density)})
    return cfg


class Episode:
    def __init__(self, name, density, aggressiveness, seed, fail_at_step=-1):
        if name not in ENV_IDS:
            raise ValueError(f"unknown environment {name!r}; expected one of {sorted(ENV_IDS)}")
        self.name = name
        self.aggressiveness = float(aggressiveness)
        self.fail_at_step = int(fail_at_step)
        self.env = gym.make(ENV_IDS[name], config=_config(name, density))
        self.env.reset(seed=int(seed))
        self.u = self.env.unwrapped
        self.dt = 1.0 / self.u.config["simulation_frequency"]
        self.steps = 0
        self.next_id = 0
        ego = self.u.vehicle
        self.ego = ego
        self.pending = None
        ego.act = lambda action=None: None

        def teleport(dt, ego=ego, ep=self):
            if ep.pending is not None:
                x, y, h, v = ep.pending
                ego.position = [x, y]
                ego.heading = h
                ego.speed = v
                ep.pending = None
            ego.on_state_update()

        ego.step = teleport
        self._tune()

    def _tune(self):
        a = self.aggressiveness
        for v in self.u.road.vehicles:
            if v is self.ego or getattr(v, "_s2sim_tuned", False) or not hasattr(v, "TIME_WANTED"):
                continue
            # IDM: shorter time gap and jam distance, harder acceleration; MOBIL: more eager lane changes.
            v.TIME_WANTED = 1.5 * (1.0 - 0.6 * a)
            v.DISTANCE_WANTED = 10.0 * (1.0 - 0.6 * a)
            v.COMFORT_ACC_MAX = 3.0 * (1.0 + a)
            v.LANE_CHANGE_MIN_ACC_GAIN = 0.2 * (1.0 - 0.9 * a)
            v.LANE_CHANGE_MAX_BRAKING_IMPOSED = 2.0 * (1.0 + 2.0 * a)
            v._s2sim_tuned = True

    def _vid(self, v):
        if not hasattr(v, "_s2sim_id"):
            v._s2sim_id = self.next_id
            self.next_id += 1
        return v._s2sim_id

    def snapshot(self):
        """(time, ego, others): ego = (x, y, heading, speed, length, width, crashed, lane_from, lane_to, lane_id);
        others = [(id, x, y, heading, speed, length, width, crashed)]."""
        ego = self.ego
        li = ego.lane_index or ("", "", 0)
        e = (float(ego.position[0]), float(ego.position[1]), float(ego.heading), float(ego.speed),
             float(ego.LENGTH), float(ego.WIDTH), bool(ego.crashed), str(li[0]), str(li[1]), int(li[2]))
        self._vid(ego)
        others = []
        for v in self.u.road.vehicles:
            if v is ego:
                continue
            others.append((self._vid(v), float(v.position[0]), float(v.position[1]), float(v.heading),
                           float(v.speed), float(v.LENGTH), float(v.WIDTH), bool(v.crashed)))
        return (float(self.steps * self.dt), e, others)

    def step(self, x, y, h, v):
        """Sets the ego's next state (applied inside road.step, in vehicle order) and advances the world 0.1 s."""
        if self.steps == self.fail_at_step:
            raise RuntimeError(f"injected failure at step {self.steps}")
        self.pending = (x, y, h, v)
        self.u._simulate(None)
        self.u.time += self.dt
        if self.name == "intersection":
            self.u._clear_vehicles()
            self.u._spawn_vehicle(spawn_probability=self.u.config["spawn_probability"])
        self.steps += 1
        self._tune()
        return self.snapshot()

    def lanes(self, x, y, radius, step_m):
        """Every lane with a part within `radius` of (x, y): (from, to, index, centre, left, right, speed_limit,
        width, next), polylines sampled every `step_m` over the part of the lane within reach, `next` the lanes
        highway-env lets a vehicle take after this one ([`_next_lanes`]) as `from>to>index`."""
        out = []
        graph = self.u.road.network.graph
        for fr in graph:
            for to in graph[fr]:
                for i, lane in enumerate(graph[fr][to]):
                    s0, lat = lane.local_coordinates([x, y])
                    lo = max(0.0, s0 - radius)
                    hi = min(lane.length, s0 + radius)
                    if type(lane).__name__ != "StraightLane":
                        # Curved lanes: local coordinates far from the lane are not meaningful; test samples.
                        lo, hi = 0.0, lane.length
                    if hi - lo < 0.5:
                        continue
                    # The centreline covers the lane itself, [lo, hi], so it ends where the next lane starts: the
                    # Rust side links lanes by these endpoints, and NAVSIM's centerline concatenates them.
                    n = max(2, int(math.ceil((hi - lo) / step_m)) + 1)
                    ss = [lo + (hi - lo) * k / (n - 1) for k in range(n)]
                    c = [lane.position(s, 0.0) for s in ss]
                    if min((p[0] - x) ** 2 + (p[1] - y) ** 2 for p in c) > radius * radius:
                        continue
                    # The polygons of consecutive lanes overlap by 0.5 m, as real map polygons do: the scorer's
                    # point-in-polygon test is strict, so a corner exactly on the seam between two lanes would read
                    # as off-road. (Extending the centreline too would put its ends 1 m apart, past the 1 m linking
                    # tolerance on straight seams, and zig-zag the concatenated route centreline back 1 m at each.)
                    ss_poly = [lo - 0.5] + ss + [hi + 0.5]
                    left = [lane.position(s, -lane.width_at(s) / 2) for s in ss_poly]
                    right = [lane.position(s, lane.width_at(s) / 2) for s in ss_poly]
                    f = lambda pts: [(float(p[0]), float(p[1])) for p in pts]
                    out.append((str(fr), str(to), i, f(c), f(left), f(right),
                                float(lane.speed_limit) if lane.speed_limit is not None else -1.0,
                                float(lane.width_at(ss[0])), _next_lanes(graph, fr, to, i)))
        return out

    def route(self, horizon):
        """The ego's route as lane edges (from, to) from its current lane on: its planned route when it has one,
        else the road ahead (`next_lane`, keeping the lane index)."""
        ego = self.ego
        net = self.u.road.network
        cur = ego.lane_index
        edges = [(cur[0], cur[1])]
        route = getattr(ego, "route", None) or []
        idx = None
        for k, r in enumerate(route):
            if (r[0], r[1]) == (cur[0], cur[1]):
                idx = k
        if idx is not None:
            for r in route[idx + 1:]:
                edges.append((r[0], r[1]))
        li = cur
        if idx is not None:
            # Past the planned destination the road may go on (the roundabout's exit lane `nx>nxs` continues as
            # `nxs>nxr`): follow it while there is exactly one edge that continues a lane of the last one (starts
            # where it ends, heading within 45°), so the route and its centerline do not stop at the destination
            # node, where PDM-Closed would brake to a halt. No randomness is drawn.
            graph = net.graph
            while len(edges) < horizon:
                a, b = edges[-1]
                nexts = [c for c in graph.get(b, {}) if (b, c) not in edges and _continues(graph, a, b, c)]
                if len(nexts) != 1:
                    break
                edges.append((b, nexts[0]))
            return [(str(a), str(b)) for a, b in edges]
        while len(edges) < horizon:
            try:
                nxt = net.next_lane(li, route=None, position=ego.position, np_random=self.u.np_random)
            except Exception:
                break
            if not nxt or (nxt[0], nxt[1]) == (li[0], li[1]) or (nxt[0], nxt[1]) in edges[:-1]:
                break
            if (nxt[0], nxt[1]) != edges[-1]:
                edges.append((nxt[0], nxt[1]))
            li = nxt
        return [(str(a), str(b)) for a, b in edges]

    def close(self):
        self.env.close()


def _next_lanes(graph, a, b, i):
    """The lanes a vehicle on lane (a, b, i) can go on to, as highway-env's `RoadNetwork.next_lane` chooses them:
    on every road (b, c) leaving its end node, the same lane index when both roads have as many lanes, else the
    lane closest to where this lane ends. So the inner lane of a two-lane roundabout leads to the one-lane exit,
    as it does for highway-env's own vehicles, though its end is a lane width from the exit's start. Roads that turn
    back (heading change ≥ 90°, e.g. an intersection's exit node also feeding its entry) and lanes starting more than
    a lane width + 1 m away are left out."""
    lane = graph[a][b][i]
    end, h = lane.position(lane.length, 0.0), lane.heading_at(lane.length)
    out = []
    for c, lanes in graph.get(b, {}).items():
        if c == a:
            continue
        if len(lanes) == len(graph[a][b]):
            j = i
        else:
            j = min(range(len(lanes)), key=lambda k: lanes[k].distance(end))
        nxt = lanes[j]
        start, hn = nxt.position(0.0, 0.0), nxt.heading_at(0.0)
        dh = abs((hn - h + math.pi) % (2 * math.pi) - math.pi)
        if dh < math.pi / 2 and math.hypot(start[0] - end[0], start[1] - end[1]) < lane.width_at(lane.length) + 1.0:
            out.append(f"{b}>{c}>{j}")
    return out


def _continues(graph, a, b, c):
    """Whether some lane of edge b>c starts within 1 m of the end of a lane of a>b, heading within 45°."""
    for lane in graph[a][b]:
        end, h = lane.position(lane.length, 0.0), lane.heading_at(lane.length)
        for nxt in graph[b][c]:
            start, hn = nxt.position(0.0, 0.0), nxt.heading_at(0.0)
            dh = abs((hn - h + math.pi) % (2 * math.pi) - math.pi)
            if math.hypot(start[0] - end[0], start[1] - end[1]) < 1.0 and dh < math.pi / 4:
                return True
    return False


def _stage_obstacle(self, distance):
    """Test hook: a stopped, non-reactive car `distance` m ahead of the ego's centre, in the ego's lane."""
    from highway_env.vehicle.kinematics import Vehicle
    lane = self.u.road.network.get_lane(self.ego.lane_index)
    s, _ = lane.local_coordinates(self.ego.position)
    v = Vehicle(self.u.road, lane.position(s + distance, 0.0), heading=lane.heading_at(s + distance), speed=0.0)
    self.u.road.vehicles.append(v)
    return self._vid(v)


Episode.stage_obstacle = _stage_obstacle

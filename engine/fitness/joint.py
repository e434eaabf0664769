"""The fitness of several people's poses in one launch, each against their own observation.

When several people are tracked, each person's swarm is scored against an observation made
for them (``Observation.with_hidden``: others' pixels out, hidden ones not cared for) with
their own body. ``JointFitness`` holds G such observations and bodies at once (groups) and
scores the poses of all of them in one kinematics and one scoring launch:

    joint = JointFitness(cameras, config=FitnessConfig(occlusion=True))
    joint.set_observations([obs0, obs1], [body0, body1])      # once per frame
    f0, f1 = joint.evaluate_groups([poses0, poses1])           # (N0,), (N1,)

Each pose's score is exactly the one ``Fitness(cameras, body_g, config=config)`` gives it on
observation g (the same kernel code per pose, built with ``-DSC_GROUPS``: each work-item
reads its pose's group, then that group's body, silhouette, care bits, edge distances and
keypoints). The groups' images lie one after another in one buffer each; groups whose
observations share one edge-distance array (the background subtraction's, shared by all
the people of a frame) share one copy. All observations must be of one size and scale.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..vision.observation import Observation
from ..world.body import Body
from ..world.pose import POSE_SIZE
from .host import Fitness, FitnessConfig, body_record, combine, cl


class JointFitness(Fitness):
    """A ``Fitness`` over G groups (people): ``set_observations`` then ``evaluate_groups``.

    ``JointFitness(cameras, device=None, config=None, build_options=(), keypoint_map=None)``
    as ``Fitness`` without a body (each group brings its own). ``evaluate(observation,
    poses)`` scores against one observation with ``self.body`` (one group).
    """

    def __init__(self, cameras, device=None, config: FitnessConfig | None = None,
                 build_options: tuple[str, ...] = (), keypoint_map=None, body: Body | None = None):
        self._group_host = np.zeros(0, np.int32)
        self._group_buf = None
        self._slots_buf = None
        self._bodies: tuple[Body, ...] = ()
        self._observations: tuple[Observation, ...] = ()
        super().__init__(cameras, body, device=device, config=config,
                         build_options=tuple(build_options) + ("-DSC_GROUPS",), keypoint_map=keypoint_map)

    @property
    def groups(self) -> int:
        """G, the groups of the last ``set_observations``."""
        return len(self._observations)

    # ---------------------------------------------------------------- buffers
    def _ensure_capacity(self, n: int) -> None:
        if n > self._capacity:
            cap = max(n, 64)
            cap = (cap + 255) // 256 * 256
            self._group_host = np.zeros(cap, np.int32)
            mf = cl.mem_flags
            if self._zero_copy:
                self._group_buf = cl.Buffer(self.context, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=self._group_host)
            else:
                self._group_buf = cl.Buffer(self.context, mf.READ_ONLY, self._group_host.nbytes)
        super()._ensure_capacity(n)

    def _kinematics_extra(self) -> tuple:
        return (self._group_buf,)

    def _score_extra(self) -> tuple:
        return (self._group_buf, self._slots_buf)

    def set_body(self, body: Body) -> None:
        """The body of ``evaluate``'s one group (``set_observations`` brings a body per group)."""
        super().set_body(body)
        self._observations, self._bodies, self._obs = (), (), None

    def set_observation(self, observation: Observation) -> None:
        """One group: ``observation`` with ``self.body``."""
        self.set_observations([observation], [self.body])

    def set_observations(self, observations: Sequence[Observation], bodies: Sequence[Body]) -> None:
        """Upload G observations (one frame, one per person) and their bodies (once per frame)."""
        observations, bodies = tuple(observations), tuple(bodies)
        if not observations or len(observations) != len(bodies):
            raise ValueError(f"need one body per observation, got {len(observations)} observations and "
                             f"{len(bodies)} bodies")
        for b in bodies:
            if not isinstance(b, Body):
                raise TypeError(f"bodies must be swarmcap Bodies, got {type(b).__name__}")
        ups = [self._images(o) for o in observations]
        first = ups[0]
        for o, up in zip(observations[1:], ups[1:]):
            if (up.width, up.height) != (first.width, first.height) or o.scale != observations[0].scale:
                raise ValueError("the observations of one JointFitness must be of one size and scale, got "
                                 f"{first.width}x{first.height} and {up.width}x{up.height}")
        G = len(ups)
        # edge distances: one copy per distinct array (the people of a frame share theirs)
        edt_at: dict[int, int] = {}
        edts: list[np.ndarray] = []
        size = first.edt.size
        for o in observations:
            if id(o.edge_distance) not in edt_at:
                edt_at[id(o.edge_distance)] = len(edts) * size
                edts.append(np.asarray(o.edge_distance, dtype=np.float32))
        flat = np.zeros(len(edts) * size + 16, dtype=np.float32)     # padded as Fitness pads it
        for k, e in enumerate(edts):
            flat[k * size:(k + 1) * size] = e.ravel()
        slots = np.zeros((G, 4), np.int32)
        sil_words = first.sil.size
        for g, o in enumerate(observations):
            slots[g] = (g * sil_words, edt_at[id(o.edge_distance)], g * first.kp.size, 0)
        mf = cl.mem_flags
        ro = mf.READ_ONLY | mf.COPY_HOST_PTR
        self._sil_buf = cl.Buffer(self.context, ro, hostbuf=np.concatenate([u.sil for u in ups]))
        if self._occlusion:
            self._care_buf = cl.Buffer(self.context, ro, hostbuf=np.concatenate([u.care for u in ups]))
        self._edt_buf = cl.Buffer(self.context, ro, hostbuf=flat)
        if self._keypoints:
            self._kp_buf = cl.Buffer(self.context, ro, hostbuf=np.concatenate([u.kp for u in ups]))
        self._slots_buf = cl.Buffer(self.context, ro, hostbuf=slots)
        self._body_buf = cl.Buffer(self.context, ro, hostbuf=np.concatenate([body_record(b) for b in bodies]))
        self._set_images(first)
        self._sil_areas = np.stack([u.sil_area for u in ups])              # (G, V)
        self._kp_weight_sums = np.stack([u.kp_weight_sum for u in ups])    # (G, V)
        self._sil_area, self._kp_weight_sum = self._sil_areas[0], self._kp_weight_sums[0]
        self._observations, self._bodies = observations, bodies
        self._obs = observations[0]
        if self._capacity:
            self._k_kin.set_arg(1, self._body_buf)
        self._bind_observation_args()

    # ---------------------------------------------------------------- launches
    def _write_groups(self, sizes: Sequence[int]) -> None:
        """Group ids of the next launch's poses: ``sizes[g]`` poses of group g, in order."""
        n = int(sum(sizes))
        self._ensure_capacity(n)
        self._group_host[:n] = np.repeat(np.arange(len(sizes), dtype=np.int32), sizes)
        if not self._zero_copy:
            cl.enqueue_copy(self.queue, self._group_buf, self._group_host[:n], is_blocking=False)

    def launch_geometry(self, poses: np.ndarray, project: bool = True, checked: bool = False,
                        sizes: Sequence[int] | None = None) -> int:
        """As ``Fitness.launch_geometry``; ``sizes``: poses per group in order (None: all of
        group 0)."""
        n = int(np.shape(poses)[0]) if np.ndim(poses) == 2 else 1
        self._write_groups([n] if sizes is None else sizes)
        return super().launch_geometry(poses, project=project, checked=checked)

    def evaluate_groups(self, poses: Sequence[np.ndarray], terms: bool = False):
        """Scores ``[(N_g,)]`` float64 of poses ``[(N_g, D)]``, group g's against observation g
        of the last ``set_observations`` with body g; ``terms=True``: ``(scores, [FitnessTerms])``."""
        G = self.groups
        if len(poses) != G:
            raise ValueError(f"need poses for each of the {G} groups, got {len(poses)}")
        arrays = [np.asarray(p, dtype=np.float64).reshape(-1, POSE_SIZE) for p in poses]
        sizes = [len(p) for p in arrays]
        n = int(sum(sizes))
        bounds = np.cumsum([0] + sizes)
        if n == 0:
            return ([np.zeros(0) for _ in sizes], []) if terms else [np.zeros(0) for _ in sizes]
        P = self._check_poses(np.concatenate(arrays))
        self.launch_geometry(P, project=False, checked=True, sizes=sizes)
        out = self._scored_terms(n)
        kp = out[..., 4] if self._keypoints else None
        if not terms:
            group = self._group_host[:n]
            scores = combine(out[..., 0], out[..., 1], self._sil_areas[group], out[..., 2], out[..., 3] > 0.5,
                             self.config, kp, self._kp_weight_sums[group])[0]
            return [scores[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
        got = [combine(out[a:b, :, 0], out[a:b, :, 1], self._sil_areas[g][None], out[a:b, :, 2],
                       out[a:b, :, 3] > 0.5, self.config, None if kp is None else kp[a:b],
                       self._kp_weight_sums[g]) for g, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]
        return [s for s, _ in got], [t for _, t in got]

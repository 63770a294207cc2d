"""``reach-jax view``: the posture query and the balance loop in a live 3-D web view (viser).

One :class:`Viewer` owns a viser server. The Posture tab: drag the target gizmo (or type its
coordinates), move the mm_des and W_S sliders, pick the hand(s); each change re-runs the warm posture
query (:class:`~reach_jax.viewer.query.PostureQuery`) and redraws the stick figure of the simplified model
(paper Fig. 2), each reaching hand's manipulability ellipsoid, the status and the solve time. A
"workspace" toggle draws a batch of targets coloured by status or manipulability. The Balance tab plays
back a pendulum rollout (paper §3): the ZMP and its trail on the support polygon, over a time slider.

Changes are coalesced: the GUI's callbacks only note that something moved, and one worker thread answers
the latest state, so a fast drag never queues stale queries.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time

import numpy as np

from reach_jax.viewer import scene
from reach_jax.viewer.playback import CONTROLLERS, SCENARIOS, balance_run, frame
from reach_jax.viewer.query import PostureQuery

_BONE_RGB = (40, 90, 200)
_ELLIPSOID_RGB = {"right": (240, 150, 40), "left": (160, 80, 220)}


class Viewer:
    """The viser scene, its GUI and the worker that answers changes.

    Args:
        query: a warm (or to be warmed) :class:`PostureQuery`; default DRC-Hubo.
        host, port: where the server listens (default loopback only).
        workspace_n: targets in the workspace batch (solved the first time it is shown).
        replay: a :class:`~reach_jax.humanoid.replay.Replay` of this robot's removal, played back in the
            Balance tab (the robot's meshes, the box, the ZMP on the support polygon).

    Attributes:
        answer: the :class:`~reach_jax.viewer.query.Answer` drawn last. run: the pendulum run of the
            Balance tab (None before one). workspace: ``((hand, mm_des), targets, status, mm)`` of the
            workspace batch last solved (None before it is first shown).
    """

    def __init__(self, query: PostureQuery | None = None, host: str = "127.0.0.1", port: int = 8080,
                 workspace_n: int = 10_000, replay=None):  # fmt: skip
        import viser

        self.query = query if query is not None else PostureQuery()
        self.workspace_n = int(workspace_n)
        if replay is not None:
            _check_replay(replay, self.query)
        self.replay = replay
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: the CLI prints its own address line
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.answer = None
        self.revision = 0  # answers drawn so far
        self.run = None  # the balance tab's rollout
        self.workspace = None
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # one query at a time (the worker, the workspace)
        self._scene_lock = threading.RLock()  # the mesh nodes: the posture and the replay both pose them
        self._done = threading.Condition()  # changes asked for and answered (wait_idle)
        self._asked = self._answered = 0
        self._threads_lock = threading.Lock()
        self._threads = []  # helpers that may be inside a compile: close() waits for them
        self._build_scene()
        self._build_gui()
        self._worker = self._start(self._loop, "reach-jax-view")
        self.changed()

    def _start(self, target, name: str, *args) -> threading.Thread:
        t = threading.Thread(target=target, args=args, name=name, daemon=True)
        t.start()
        with self._threads_lock:
            self._threads = [x for x in self._threads if x.is_alive()] + [t]
        return t

    def warm_in_background(self, hands) -> None:
        """Compile the queries of the other hand modes in a helper thread (the first drag need not wait)."""
        self._start(self.query.warm, "reach-jax-warm", hands)

    # -- the server API (also what the GUI's callbacks call) --------------------------------------------

    def set_target(self, hand: str, xyz) -> None:
        """Move the target of ``hand`` ("right" or "left") to ``xyz`` (m) and re-run the query."""
        xyz = tuple(float(v) for v in np.asarray(xyz, np.float64).reshape(3))
        self.gizmos[hand].position = xyz
        self.gui_target[hand].value = xyz
        self.changed()

    def changed(self) -> None:
        """Note that an input moved; the worker answers the latest state."""
        with self._done:
            self._asked += 1
        self._dirty.set()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until every change so far is answered (True) or ``timeout`` s pass (False)."""
        with self._done:
            goal = self._asked
            return self._done.wait_for(lambda: self._answered >= goal, timeout)

    def state(self) -> dict:
        """What is on screen now: the answer's status and posture, and the drawn nodes (for tests)."""
        a = self.answer
        return {"revision": self.revision, "status": None if a is None else a.status,
                "ok": None if a is None else a.ok, "status_text": self.gui_status.value,
                "theta": None if a is None else a.theta.tolist(), "bones": np.array(self.bones.points, copy=True),
                "ellipsoids": {h: m.visible for h, m in self.ellipsoids.items()},
                "solve_ms": None if a is None else a.solve_ms}  # fmt: skip

    def show(self, height: int = 520):
        """The live viewer inline in Jupyter (an IFrame on this server: drags and sliders work there too).

        ``self.server.scene.show()`` embeds a static snapshot of the scene instead (the whole web client,
        several MB, inside the notebook)."""
        from IPython.display import IFrame

        return IFrame(f"http://127.0.0.1:{self.port}/", width="100%", height=height)

    def close(self, timeout: float = 5.0) -> bool:
        """Stop the worker and the server. Returns False when a helper thread is still inside a compile
        after ``timeout`` s (the process should then end with ``os._exit``, not tear XLA down under it)."""
        self._stop.set()
        self._dirty.set()
        self.gui_play.value = False
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
        end = time.perf_counter() + timeout
        with self._threads_lock:
            threads = list(self._threads)
        for t in threads:
            t.join(timeout=max(0.0, end - time.perf_counter()))
        return not any(t.is_alive() for t in threads)

    # -- the scene -------------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        s = self.server.scene
        s.set_up_direction("+z")
        h = float(self.query.robot.theta01)  # the hip's height sets the scale of the view
        self.server.initial_camera.position = (2.0 * h, -2.8 * h, 2.0 * h)
        self.server.initial_camera.look_at = (0.25 * h, -0.1 * h, 0.85 * h)
        s.add_grid("/floor", width=3.0, height=3.0, cell_size=0.1, section_size=0.5, position=(0.0, 0.0, 0.0))
        q = self.query
        first = q.standing(
            {h: q.default_target(h) for h in ("right", "left")}, "STARTING", "compiling", time.perf_counter()
        )
        self.bones = s.add_line_segments("/robot/bones", scene.skeleton_segments(first.points), _BONE_RGB,
                                         thickness=0.03)  # fmt: skip
        self.joints = s.add_point_cloud("/robot/joints", scene.joint_points(first.points).astype(np.float32),
                                        (20, 20, 30), point_size=0.04, point_shape="circle")  # fmt: skip
        self.feet = s.add_line_segments("/robot/feet", scene.feet_outline(first.points), (60, 60, 60),
                                        thickness=0.008)  # fmt: skip
        sup = scene.support_outline(first.points) if q.body is None else scene.polygon_outline(q.body.support())
        self.support = s.add_line_segments("/robot/support", sup, (30, 150, 60), thickness=0.012)
        self.meshes = []
        if q.body is not None:  # a Menagerie robot: its own meshes, posed whole-body
            pos, quat = q.body.pose(q.body.home())
            for i, mesh in enumerate(q.body.meshes()):
                self.meshes.append(s.add_mesh_simple(f"/body/{mesh.name}", mesh.vertices, mesh.faces, color=mesh.rgb,
                                                     position=pos[i], wxyz=quat[i]))  # fmt: skip
        self.ellipsoids = {}
        for h in ("right", "left"):
            v, f = scene.ellipsoid_mesh(np.zeros(3), 0.05 * np.eye(3))
            self.ellipsoids[h] = s.add_mesh_simple(f"/robot/ellipsoid_{h}", v, f, color=_ELLIPSOID_RGB[h],
                                                   opacity=0.45, visible=False)  # fmt: skip
        self.gizmos = {}
        for h in ("right", "left"):
            g = s.add_transform_controls(f"/target_{h}", scale=0.35 * q.reach(), disable_rotations=True,
                                         position=tuple(q.default_target(h)), visible=h == "right")  # fmt: skip
            g.on_update(lambda _e, h=h: self._gizmo_moved(h))
            s.add_icosphere(f"/target_{h}/marker", radius=0.02, color=(220, 30, 30))  # moves with the gizmo
            self.gizmos[h] = g
        self.cloud = s.add_point_cloud("/workspace", np.zeros((1, 3), np.float32), (0, 0, 0), point_size=0.006,
                                       precision="float32", visible=False)  # fmt: skip
        self.zmp = s.add_point_cloud("/balance/zmp", np.zeros((1, 3), np.float32), (220, 30, 30), point_size=0.04,
                                     point_shape="circle", precision="float32", visible=False)  # fmt: skip
        self.trail = s.add_line_segments("/balance/trail", np.zeros((1, 2, 3)), (220, 30, 30), thickness=0.006,
                                         visible=False)  # fmt: skip
        self.pole = s.add_line_segments("/balance/pole", np.zeros((1, 2, 3)), (60, 60, 200), thickness=0.03,
                                        visible=False)  # fmt: skip
        self.sole = s.add_line_segments("/balance/support", np.zeros((4, 2, 3)), (30, 150, 60), thickness=0.012,
                                        visible=False)  # fmt: skip
        self.box = None
        if self.replay is not None:
            dims = tuple(float(2 * h) for h in self.replay.box_half)
            self.box = s.add_box("/balance/box", dimensions=dims, color=(190, 120, 50), visible=False)

    # -- the GUI ---------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Posture"):
            q = self.query
            self.gui_hand = gui.add_dropdown("hand", q.hand_modes, initial_value="right")
            step = max(1e-4, round(q.mm_max / 200, 4))
            self.gui_mm = gui.add_slider("mm_des", min=step, max=round(1.2 * q.mm_max, 4), step=step,
                                         initial_value=q.mm_default)  # fmt: skip
            self.gui_w = [gui.add_slider(f"W_S {k}", min=0.1, max=100.0, step=0.1, initial_value=1.0)
                          for k in ("θ1 height", "θ2 pitch", "θ3 yaw")]  # fmt: skip
            self.gui_target = {h: gui.add_vector3(f"{h} target (m)", tuple(self.query.default_target(h)), step=0.01)
                               for h in ("right", "left")}  # fmt: skip
            self.gui_target["left"].visible = False
            self.gui_status = gui.add_text("status", "compiling the posture query …", disabled=True)
            self.gui_ms = gui.add_number("solve (ms)", 0.0, disabled=True)
            self.gui_ws = gui.add_checkbox("workspace", False)
            self.gui_ws_by = gui.add_dropdown("colour by", ("status", "mm"), initial_value="status")
            self.gui_ws_text = gui.add_text("reached", f"{self.workspace_n} targets, solved when first shown",
                                            disabled=True)  # fmt: skip
            self.gui_simple = gui.add_checkbox("simplified model", q.body is None)
        with tabs.add_tab("Balance"):
            sources = ("pendulum",) if self.replay is None else ("removal (file)", "pendulum")
            self.gui_source = gui.add_dropdown("rollout", sources, initial_value=sources[0])
            self.gui_scenario = gui.add_dropdown("scenario", SCENARIOS, initial_value="lift-release")
            self.gui_ctrl = gui.add_dropdown("controller", CONTROLLERS, initial_value="paper")
            self.gui_sim = gui.add_button("simulate")
            self.gui_time = gui.add_slider("time (s)", min=0.0, max=5.0, step=0.01, initial_value=0.0, disabled=True)
            self.gui_play = gui.add_checkbox("play", False, disabled=True)
            self.gui_bal = gui.add_text("balance", "press simulate (the first run compiles, about a minute)",
                                        disabled=True)  # fmt: skip
        for h in (self.gui_mm, *self.gui_w):
            h.on_update(lambda _e: self.changed())
        self.gui_hand.on_update(lambda _e: self._hand_changed())
        for h in ("right", "left"):
            self.gui_target[h].on_update(lambda _e, h=h: self._typed(h))
        self.gui_ws.on_update(lambda _e: self._show_workspace())
        self.gui_ws_by.on_update(lambda _e: self._show_workspace())
        self.gui_simple.on_update(lambda _e: self._show_simplified())
        self.gui_sim.on_click(lambda _e: self._start(self.simulate, "reach-jax-balance"))
        self.gui_time.on_update(lambda _e: self.draw_frame())
        self.gui_source.on_update(lambda _e: self._source_changed())
        self.gui_play.on_update(lambda _e: self._start(self._play, "reach-jax-play") if self.gui_play.value else None)
        self._show_simplified()
        self._source_changed()

    def _gizmo_moved(self, hand: str) -> None:
        p = tuple(float(v) for v in self.gizmos[hand].position)
        if tuple(self.gui_target[hand].value) != p:
            self.gui_target[hand].value = p
        self.changed()

    def _typed(self, hand: str) -> None:
        p = tuple(float(v) for v in self.gui_target[hand].value)
        if tuple(float(v) for v in self.gizmos[hand].position) != p:
            self.gizmos[hand].position = p
        self.changed()

    def _hand_changed(self) -> None:
        mode = self.gui_hand.value
        for h in ("right", "left"):
            on = mode in (h, "both")
            self.gizmos[h].visible = on
            self.gui_target[h].visible = on
        self.changed()

    def _show_simplified(self) -> None:
        for node in (self.bones, self.joints, self.feet):
            node.visible = bool(self.gui_simple.value)

    # -- the worker ------------------------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._dirty.wait()
            if self._stop.is_set():
                return
            self._dirty.clear()
            with self._done:
                upto = self._asked
            targets = {h: np.array(self.gizmos[h].position, np.float64) for h in ("right", "left")}  # a copy
            t0 = time.perf_counter()
            with self._lock:
                try:
                    a = self.query.solve(targets, hand=self.gui_hand.value, mm_des=float(self.gui_mm.value),
                                         weights=[float(w.value) for w in self.gui_w])  # fmt: skip
                except Exception as e:  # shown in the status panel, with the standing robot; the server goes on
                    a = self.query.standing(targets, "ERROR", f"error: {e}", t0)
                self._draw(a)
            with self._done:
                self._answered = max(self._answered, upto)
                self._done.notify_all()

    def _pose_meshes(self, qpos) -> None:
        with self._scene_lock:
            pos, quat = self.query.body.pose(qpos)
            for i, node in enumerate(self.meshes):
                node.position, node.wxyz = pos[i], quat[i]

    def _draw(self, a) -> None:
        if a.qpos is not None and (self.replay is None or self._playing() is not self.replay):
            self._pose_meshes(a.qpos)  # unless a removal replay holds the robot
        self.bones.points = scene.skeleton_segments(a.points).astype(np.float32)
        self.bones.colors = np.asarray(_BONE_RGB if a.ok else scene.STANDING_RGB, np.uint8)
        self.joints.points = scene.joint_points(a.points).astype(np.float32)
        for h, mesh in self.ellipsoids.items():
            if h in a.ellipsoids:
                v, _ = scene.ellipsoid_mesh(*a.ellipsoids[h])
                mesh.vertices = v
                mesh.visible = True
            else:
                mesh.visible = False
        self.gui_status.value = a.summary()
        self.gui_ms.value = round(a.solve_ms, 1)
        self.answer = a
        self.revision += 1

    # -- the workspace ---------------------------------------------------------------------------------

    def _workspace_key(self) -> tuple:
        return ("left" if self.gui_hand.value == "left" else "right", float(self.gui_mm.value))

    def _show_workspace(self) -> None:
        if not self.gui_ws.value:
            self.cloud.visible = False
        elif self.workspace is None or self.workspace[0] != self._workspace_key():
            self._start(self._solve_workspace, "reach-jax-workspace")  # in a helper that close() waits for
        else:
            self._draw_workspace()

    def _solve_workspace(self) -> None:
        with self._lock:
            key = self._workspace_key()  # solved again when shown after the hand or mm_des changed
            if self.workspace is None or self.workspace[0] != key:
                self.gui_ws_text.value = f"solving {self.workspace_n} targets (the first time compiles) …"
                hand, mm = key
                try:
                    self.workspace = (key, *self.query.workspace(self.workspace_n, hand=hand, mm_des=mm))
                except Exception as e:
                    self.gui_ws_text.value = f"error: {e}"
                    return
                ok = int(np.sum(np.isfinite(self.workspace[3])))
                self.gui_ws_text.value = f"{ok} of {self.workspace_n} targets reached ({hand} hand, mm_des {mm:g})"
        if self.gui_ws.value:
            self._draw_workspace()

    def _draw_workspace(self) -> None:
        _, pts, status, mm = self.workspace
        self.cloud.points = pts.astype(np.float32)
        self.cloud.colors = scene.workspace_colors(status, mm, self.gui_ws_by.value)
        self.cloud.visible = True

    # -- the balance tab -------------------------------------------------------------------------------

    def simulate(self) -> None:
        """Run the Balance tab's pendulum scenario with its controller (what the "simulate" button runs)."""
        self.gui_sim.disabled = True
        self.gui_bal.value = f"simulating {self.gui_scenario.value} with {self.gui_ctrl.value} …"
        try:
            self.run = balance_run(self.gui_scenario.value, self.gui_ctrl.value)
        except Exception as e:
            self.gui_bal.value = f"error: {e}"
            return
        finally:
            self.gui_sim.disabled = False
        r = self.run
        self.gui_source.value = "pendulum"
        self._source_changed()
        held = "held: the ZMP stayed on the soles" if r.held else "the ZMP left the soles"
        self.gui_bal.value = f"{r.scenario}, {r.controller}: {held} (min margin {1e3 * r.margin.min():.1f} mm)"
        self.gui_time.value = 0.0  # draws the first frame (the slider's callback)

    def _playing(self):
        """The rollout the time slider drives: the removal file or the pendulum run (None before a run)."""
        return self.replay if self.gui_source.value.startswith("removal") else self.run

    def _source_changed(self) -> None:
        r = self._playing()
        pendulum = r is not self.replay or r is None
        self.gui_scenario.visible = self.gui_ctrl.visible = self.gui_sim.visible = pendulum
        if self.box is not None:
            self.box.visible = not pendulum
        self.pole.visible = pendulum and r is not None
        for node in (self.zmp, self.trail, self.sole):
            node.visible = r is not None
        self.gui_time.disabled = self.gui_play.disabled = r is None
        if pendulum and self.meshes and self.answer is not None and self.answer.qpos is not None:
            self._pose_meshes(self.answer.qpos)  # the robot back at the posture query's answer
        if r is None:
            self.gui_play.value = False
            return
        sole = scene.box_outline(*r.support) if pendulum else scene.polygon_outline(r.support)
        self.sole.points = sole.astype(np.float32)
        self.gui_time.max = float(r.t[-1])
        if not pendulum:
            ok = "removed" if r.success else "NOT removed"
            self.gui_bal.value = f"{r.robot}: {r.mass:g} kg box, {ok}; least ZMP margin {1e3 * r.margin.min():.0f} mm"
        self.draw_frame()

    def draw_frame(self) -> None:
        """Draw the Balance tab's rollout at the time slider's value (what moving the slider does)."""
        r = self._playing()
        if r is None:
            return
        f = frame(r, float(self.gui_time.value))
        self.zmp.points = f["zmp"][None].astype(np.float32)
        self.trail.points = f["trail"].astype(np.float32)
        if r is self.replay:
            self._pose_meshes(r.qpos[f["k"]])
            self.box.position = tuple(r.box[f["k"]])
        else:
            top = np.array([f["u"][0], f["u"][1], r.com_height])
            self.pole.points = np.array([[[0.0, 0.0, 0.0], top]], np.float32)

    def _play(self) -> None:
        t0 = time.perf_counter() - float(self.gui_time.value)
        while self.gui_play.value and self._playing() is not None and not self._stop.is_set():
            t = time.perf_counter() - t0
            if t > float(self._playing().t[-1]):
                t0, t = time.perf_counter(), 0.0
            self.gui_time.value = round(t, 2)
            time.sleep(1 / 30)


def serve(robot: str = "drc-hubo", host: str = "127.0.0.1", port: int = 8080, workspace_n: int = 10_000,
          on_ready=None, replay=None) -> bool:  # fmt: skip
    """Start the viewer and serve until Ctrl-C, then stop. ``on_ready(viewer, warm_s, drag_ms)`` is called once
    the query is compiled (the CLI prints the address there). Returns :meth:`Viewer.close`'s answer."""
    query = PostureQuery(robot)
    if replay is not None:
        _check_replay(replay, query)  # before the compile
    t0 = time.perf_counter()
    query.warm(("right",))  # the others compile in the background, while the user looks
    drag_ms = float(np.median([query.solve({"right": query.default_target("right")}).solve_ms for _ in range(5)]))
    warm_s = time.perf_counter() - t0
    v = Viewer(query, host=host, port=port, workspace_n=workspace_n, replay=replay)
    v.wait_idle(60)
    v.warm_in_background(tuple(h for h in query.hand_modes if h != "right"))
    if on_ready is not None:
        on_ready(v, warm_s, drag_ms)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    return v.close()


def _check_replay(replay, query: PostureQuery) -> None:
    from reach_jax.errors import InvalidParameterError

    if query.body is None or replay.robot != query.robot.name or replay.qpos.shape[1] != query.body.rig.m.nq:
        raise InvalidParameterError(f"the replay is of {replay.robot!r}, the viewer shows {query.robot.name!r}: "
                                    "start it with that robot's --robot")  # fmt: skip

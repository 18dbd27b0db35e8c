"""Matplotlib drawing of the robot: guide columns, star, arms, tool and the reference path."""

from __future__ import annotations

import numpy as np

from psp3_gym.robot import PSP3Robot


class Renderer:
    """Draws one robot state per call; ``human=True`` shows a window, otherwise off-screen.

    Args:
        robot: the robot model (for the geometry).
        reference_tip: (T, 3) reference tip path, m, drawn as a dashed line.
        human: show an interactive window instead of returning RGB arrays.
        size: figure size in pixels (width, height).
    """

    def __init__(self, robot: PSP3Robot, reference_tip: np.ndarray, human: bool = False, size=(480, 480)):
        import matplotlib
        if not human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.figure import Figure

        self.robot, self.reference_tip, self.human = robot, np.asarray(reference_tip), human
        dpi = 80
        self.figure = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi) if human else \
            Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        if not human:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            FigureCanvasAgg(self.figure)
        self.axes = self.figure.add_subplot(projection="3d")
        self.trace: list[np.ndarray] = []

    def clear_trace(self) -> None:
        """Forget the drawn tip trace (a new episode)."""
        self.trace.clear()

    def draw(self, q: np.ndarray, tip: np.ndarray) -> np.ndarray | None:
        """Draw configuration ``q`` (m); returns an (H, W, 3) uint8 image unless ``human``."""
        p = self.robot.params
        ax = self.axes
        ax.cla()
        theta = np.deg2rad(p.column_angles_deg)
        base = np.stack([p.base_radius * np.cos(theta), p.base_radius * np.sin(theta)], axis=1)
        low, high = p.stroke
        for (x, y) in base:
            ax.plot([x, x], [y, y], [low, high], color="0.6", lw=3)
        P, _R, _ = self.robot.forward_kinematics(q)
        S = np.column_stack([base, q])
        for Si in S:
            ax.plot(*np.stack([P, Si]).T, color="tab:blue", lw=2)
            ax.scatter(*Si, color="tab:red", s=20)
        ax.plot(*np.stack([P, tip]).T, color="k", lw=2)
        self.trace.append(np.array(tip))
        ax.plot(*self.reference_tip.T, "--", color="tab:green", lw=1, label="reference")
        ax.plot(*np.array(self.trace).T, color="tab:orange", lw=1, label="tip")
        ax.set_xlim(-0.2, 0.2)
        ax.set_ylim(-0.2, 0.2)
        ax.set_zlim(low - 0.1, high)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.legend(loc="upper right")
        if self.human:
            import matplotlib.pyplot as plt
            plt.pause(0.001)
            return None
        self.figure.canvas.draw()
        return np.asarray(self.figure.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt
            plt.close(self.figure)

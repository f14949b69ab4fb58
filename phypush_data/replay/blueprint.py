"""Entity paths of a PhyPush replay and the Rerun blueprint that lays them out.

Layout: the 3-D scene (with labels and events under it) on the left; on the right, stacked and
sharing the ``time`` axis, velocity, acceleration, forces (simulation only) and, with a model
run, both attention maps over the model window, so the transient and the steady phase line up
across plots. ``rerun.blueprint`` is passed in by ``rerun_view``: this module never imports
Rerun itself, so it loads without the optional extra.
"""
from __future__ import annotations

TIMELINE = "time"  # replay time, s: pushes one after another with PUSH_GAP_S between them
PUSH_GAP_S = 1.0

WORLD = "/world"
TABLE = "/world/table"
OBJECT = "/world/object"
EE = "/world/ee"  # pusher pad on the end effector
EE_PATH = "/world/ee_path"
ROBOT = "/world/robot"
VELOCITY = "/plots/velocity"
ACCELERATION = "/plots/acceleration"
FORCE = "/plots/force"
ATTENTION = "/model/attention"
LABELS = "/labels"
EVENTS = "/events"
# Scalar plots draw a Clear as a hole, so pushes are not joined by a line; the 3-D scene instead
# keeps each push's last pose until the next push starts.
CLEARED_BETWEEN_PUSHES = ("/plots", "/model")

# entity -> (legend name, RGB, line width in UI points); one entity per series keeps them
# separately selectable and lets tests count samples per signal.
SERIES = {
    f"{VELOCITY}/ee_measured": ("EE measured", (31, 119, 180), 1.5),
    f"{VELOCITY}/ee_commanded": ("EE commanded", (150, 150, 150), 1.0),
    f"{VELOCITY}/object": ("object (sim)", (255, 127, 14), 1.5),
    f"{VELOCITY}/model_window": ("model window (input)", (44, 160, 44), 4.0),
    f"{ACCELERATION}/ee": ("EE", (31, 119, 180), 1.5),
    f"{ACCELERATION}/object": ("object (sim)", (255, 127, 14), 1.5),
    f"{FORCE}/push": ("push (pad on object)", (214, 39, 40), 1.5),
    f"{FORCE}/friction": ("friction |tangential|", (148, 103, 189), 1.5),
    f"{FORCE}/normal": ("normal", (140, 86, 75), 1.5),
    f"{FORCE}/net": ("net = m a", (23, 190, 207), 1.5),
    f"{ATTENTION}/mass": ("mass attention", (214, 39, 40), 2.5),
    f"{ATTENTION}/friction": ("friction attention", (148, 103, 189), 2.5),
}
MARKERS = {  # single points: the contact instant T_min and the transient/steady boundary
    f"{VELOCITY}/contact": ("contact T_min", (220, 20, 60), 8.0),
    f"{ACCELERATION}/contact": ("contact T_min", (220, 20, 60), 8.0),
    f"{FORCE}/contact": ("contact T_min", (220, 20, 60), 8.0),
    f"{ATTENTION}/phase_boundary": ("transient | steady", (230, 230, 230), 8.0),
}


def build(rrb, *, has_forces: bool, has_model: bool, push_span_s: float, many: bool) -> object:
    """The default blueprint. Every plot gets the same x range, so the attention over the window
    lines up with the velocity dip (transient) and the recovered sliding (steady phase): the first
    push (``push_span_s`` long) for a one-push replay, else the pushes around the time cursor."""
    import rerun as rr  # only reached from rerun_view, where Rerun is already imported

    span = push_span_s + 0.5 * PUSH_GAP_S
    if many:
        x_range = rr.TimeRange(start=rr.TimeRangeBoundary.cursor_relative(seconds=-span),
                               end=rr.TimeRangeBoundary.cursor_relative(seconds=span))
        ranges = rr.VisibleTimeRange(TIMELINE, start=x_range.start, end=x_range.end)
    else:
        x_range = rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seconds=0.0),
                               end=rr.TimeRangeBoundary.absolute(seconds=push_span_s))
        ranges = rr.VisibleTimeRange(TIMELINE, start=x_range.start, end=x_range.end)

    def plot(origin: str, name: str):
        # an explicit view_range, not link="LinkToGlobal": with the link each plot starts
        # auto-fitted to its own data and the 60-sample attention plot no longer lines up
        return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=ranges, plot_legend=rrb.PlotLegend("LeftTop"),
                                  axis_x=rrb.TimeAxis(view_range=x_range))

    plots = [plot(VELOCITY, "Velocity along the push (m/s)"), plot(ACCELERATION, "Acceleration (m/s²)")]
    if has_forces:
        plots.append(plot(FORCE, "Forces on the object (N)"))
    if has_model:
        plots.append(plot(ATTENTION, "Attention over the 60-sample window"))
    scene = rrb.Spatial3DView(origin=WORLD, name="Scene", eye_controls=rrb.EyeControls3D(
        position=(1.35, -1.05, 0.75), look_target=(0.45, 0.05, 0.12), eye_up=(0.0, 0.0, 1.0)))
    text = rrb.Tabs(rrb.TextDocumentView(origin=LABELS, name="Labels"), rrb.TextLogView(origin=EVENTS, name="Events"))
    layout = rrb.Horizontal(rrb.Vertical(scene, text, row_shares=[3, 1]), rrb.Vertical(*plots), column_shares=[2, 3])
    return rrb.Blueprint(layout, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline=TIMELINE), auto_views=False)

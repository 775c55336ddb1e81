"""Visibility as AI2-THOR defines it: frustum, distance from the agent's axis, occlusion."""


from objnav_data.sim import EmbeddedController
from objnav_data.sim.scene import AGENT_HEIGHT

from simscenes import room_scene


def visible(ctrl, object_type, x, z, yaw, horizon):
    e = ctrl.step("TeleportFull", x=x, y=AGENT_HEIGHT, z=z, rotation=yaw, horizon=horizon, standing=True)
    assert e.metadata["lastActionSuccess"], e.metadata["errorMessage"]
    return next(o["visible"] for o in e.metadata["objects"] if o["objectType"] == object_type)


def controller(scene):
    return EmbeddedController(scene, width=64, height=64, agentType="deterministic")


def test_in_view_within_range_is_visible():
    c = controller(room_scene(objects=[("GarbageCan", 1.5, 0.0, 2.25)]))
    assert visible(c, "GarbageCan", 1.5, 1.5, 0, 30)


def test_behind_a_wall_is_not_visible():
    walls = [(8, j) for j in range(1, 11)]  # a wall row at z = 2.0 between agent and object
    c = controller(room_scene(walls=walls, objects=[("GarbageCan", 1.5, 0.0, 2.4)]))
    assert not visible(c, "GarbageCan", 1.5, 1.75, 0, 30)
    open_room = controller(room_scene(objects=[("GarbageCan", 1.5, 0.0, 2.4)]))
    assert visible(open_room, "GarbageCan", 1.5, 1.75, 0, 30)


def test_behind_another_object_is_not_visible():
    c = controller(room_scene(objects=[("Mug", 1.5, 0.0, 2.25), ("Box", 1.5, 0.0, 1.85)]))
    assert not visible(c, "Mug", 1.5, 1.5, 0, 30)  # a 0.35 m box hides a 0.1 m mug behind it


def test_outside_the_frustum_is_not_visible():
    c = controller(room_scene(objects=[("GarbageCan", 2.25, 0.0, 1.5)]))
    assert not visible(c, "GarbageCan", 1.5, 1.5, 0, 30)  # 90 degrees to the right
    assert not visible(c, "GarbageCan", 1.5, 1.5, 180, 30)  # behind
    assert visible(c, "GarbageCan", 1.5, 1.5, 90, 30)  # turned towards it


def test_beyond_visibility_distance_is_not_visible():
    c = controller(room_scene(nz=16, objects=[("GarbageCan", 1.5, 0.0, 2.9)]))
    assert not visible(c, "GarbageCan", 1.5, 1.5, 0, 0)  # 1.4 m away, in the frame
    far = EmbeddedController(room_scene(nz=16, objects=[("GarbageCan", 1.5, 0.0, 2.9)]), width=64, height=64,
                             visibilityDistance=1.5)
    assert visible(far, "GarbageCan", 1.5, 1.5, 0, 0)


def test_floor_object_right_in_front_needs_looking_down():
    c = controller(room_scene(objects=[("BasketBall", 1.5, 0.0, 2.1)]))
    assert not visible(c, "BasketBall", 1.5, 1.5, 0, 0)
    assert visible(c, "BasketBall", 1.5, 1.5, 0, 30)
    assert not visible(c, "BasketBall", 1.5, 1.5, 0, -30)


def test_visibility_does_not_depend_on_frame_size():
    scene = room_scene(objects=[("Apple", 1.5, 0.0, 2.2)])
    flags = []
    for w, h in ((16, 16), (224, 224), (640, 480)):
        c = EmbeddedController(scene, width=w, height=h)
        flags.append(visible(c, "Apple", 1.5, 1.5, 0, 30))
    assert flags == [True, True, True]


def test_object_is_drawn_where_visible():
    scene = room_scene(objects=[("BasketBall", 1.5, 0.0, 2.1)])
    c = controller(scene)
    c.step("TeleportFull", x=1.5, y=AGENT_HEIGHT, z=1.5, rotation=0, horizon=30, standing=True)
    frame = c.last_event.frame.astype(int)
    orange = (frame[..., 0] > 150) & (frame[..., 1] > 50) & (frame[..., 1] < 140) & (frame[..., 2] < 60)
    assert orange.sum() > 30  # the basketball's orange is in the frame

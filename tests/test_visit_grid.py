import numpy as np

from objnav_data.env.visit_grid import visit_grid


def test_grid_index_and_nearest_cell():
    pts = np.array([(x, z) for x in np.arange(1.0, 3.01, 0.25) for z in np.arange(-1.0, 0.01, 0.25)])
    g = visit_grid(pts)
    assert g.n_grid == len(pts)
    assert g.cell_of(1.5, -0.5) == int(np.argmin(np.hypot(*(pts - (1.5, -0.5)).T)))
    assert g.cell_of(1.52, -0.47) == g.cell_of(1.5, -0.5)  # continuous positions map to their cell
    assert g.cell_of(10.0, 10.0) == int(np.argmin(np.hypot(*(pts - (10, 10)).T)))  # off-grid: nearest
    img = g.counts_image(np.arange(g.n_grid))
    i, j = g.ij[7]
    assert img[i, j] == 7


def test_observed_floor_in_front_only_and_not_through_gaps():
    # an L of reachable cells: a corridor along +z, then a branch along +x at z = 2
    pts = [(0.0, z) for z in np.arange(0.0, 3.01, 0.25)] + [(x, 2.0) for x in np.arange(0.25, 2.01, 0.25)]
    g = visit_grid(np.array(pts))
    seen = g.observed(0.0, 0.0, yaw_deg=0.0, horizon_deg=30.0, hfov_deg=79.0, vfov_deg=63.45, cam_y=0.9)
    ahead = [g.cell_of(0.0, z) for z in (0.75, 1.5, 2.5)]
    assert seen[ahead].all() and not seen[g.cell_of(0.0, 0.0)]  # the cell underfoot is below the view
    # the branch cells are off to the side beyond a missing (unreachable) corner: no line of sight
    assert not seen[g.cell_of(1.5, 2.0)]
    behind = g.observed(0.0, 1.0, yaw_deg=180.0, horizon_deg=30.0, hfov_deg=79.0, vfov_deg=63.45, cam_y=0.9)
    assert not behind[g.cell_of(0.0, 2.5)] and behind[g.cell_of(0.0, 0.0)]

"""Anomalies in the scene: the list on the scene settings and a named marker at each centroid."""

from __future__ import annotations

import math

import bpy

from .collections import kind_collection
from .selection import select_only

COLLECTION = "Anomalies"


def clear_anomalies(scene):
    markers = {item.marker for item in scene.thermal.anomalies
               if item.marker is not None and item.marker.get("thermal_anomaly")}
    scene.thermal.anomalies.clear()
    # in one call: removing them one by one costs a pass over the file's data each (a re-inspected
    # dense twin's 2,433 markers took 5 s)
    bpy.data.batch_remove(markers)
    scene.thermal["active_anomaly_index"] = -1  # no update callback: nothing to frame


def show_anomalies(scene, anomalies, units: str = "C"):
    """Replace the listed anomalies and their markers by these (thermal_addon.inspection.anomalies.Anomaly);
    units: of their values, in the markers' names ("raw" before the radiometric line: a count
    difference labelled C reads as a temperature it is not)."""
    clear_anomalies(scene)
    coll = kind_collection(COLLECTION)
    unit = "C" if units == "C" else "raw"
    for a in anomalies:
        sign = "+" if a.peak_delta_c >= 0 else ""
        marker = bpy.data.objects.new(f"{a.name} ({sign}{a.peak_delta_c:.1f} {unit}, {a.area_m2:.2f} m2)", None)
        marker.empty_display_type = "SPHERE"
        marker.empty_display_size = max(0.05, math.sqrt(a.area_m2 / math.pi))
        marker.location = a.centroid
        marker.show_name = True
        marker["thermal_anomaly"] = a.name
        coll.objects.link(marker)
        item = scene.thermal.anomalies.add()
        item.name, item.component, item.kind = a.name, a.component, a.kind
        item.area_m2, item.peak_c, item.peak_delta_c = a.area_m2, a.peak_c, a.peak_delta_c
        item.centroid = a.centroid
        item.marker = marker


def frame_anomaly(context, item):
    """Select the anomaly's marker and centre every 3D view on it (sized to the region)."""
    marker = item.marker
    if marker is None or marker.name not in context.view_layer.objects:
        return False
    select_only([marker])
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else []):
        if area.type != "VIEW_3D":
            continue
        r3d = area.spaces.active.region_3d
        r3d.view_location = marker.location
        r3d.view_distance = max(1.0, 6.0 * marker.empty_display_size)
    return True

"""Radiometric calibration in the scene: probes on the surface, the fit, applying it."""

import bpy
import numpy as np

from ..base.errors import InputError
from ..radiometry.probe_fit import fit_line, plot_fit
from .bake_result import BAKED_IMAGE, CELSIUS_IMAGE
from .collections import kind_collection
from .review import chart_image, float_image, show_review
from .surface_sampling import image_values, sample_disk

PLOT_IMAGE = "Thermal Calibration Plot"


def add_probe(scene, location, temperature_c):
    probe = scene.thermal.probes.add()
    probe.location = location
    probe.temperature_c = temperature_c
    empty = bpy.data.objects.new(f"Probe {len(scene.thermal.probes)}", None)
    empty.empty_display_type = "SPHERE"
    empty.empty_display_size = scene.thermal.probe_radius
    empty.location = location
    empty["thermal_probe"] = len(scene.thermal.probes) - 1
    kind_collection("Probes").objects.link(empty)
    return probe


def load_probes(scene, probes) -> int:
    """The survey's contact probes (radiometry.read_probes) in the Calibration panel, but for those
    already there (same place and reading: Add Thermal Projectors run again); returns how many were added."""
    have = [(tuple(p.location), p.temperature_c) for p in scene.thermal.probes]
    added = 0
    for probe in probes:
        if any(np.allclose(xyz, probe.xyz, atol=1e-5) and abs(t - probe.temperature_c) < 1e-4 for xyz, t in have):
            continue
        add_probe(scene, probe.xyz, probe.temperature_c)
        added += 1
    return added


def remove_probe(scene, index):
    probes = scene.thermal.probes
    if not 0 <= index < len(probes):
        raise InputError(f"no probe {index + 1}")
    for obj in list(bpy.data.objects):
        k = obj.get("thermal_probe")
        if k == index:
            bpy.data.objects.remove(obj)
        elif k is not None and k > index:
            obj["thermal_probe"] = k - 1
    probes.remove(index)


def fit_probes(scene, target):
    """Sample the raw texture at every probe, fit the line, store it in the scene; returns the fit."""
    image = bpy.data.images.get(BAKED_IMAGE)
    if image is None:
        raise InputError("bake a thermal texture first: there are no raw values to fit")
    settings = scene.thermal
    values = image_values(image)
    for probe in settings.probes:
        probe.raw, probe.texels = sample_disk(target, values, probe.location, settings.probe_radius)
    raw = np.array([p.raw for p in settings.probes])
    temps = np.array([p.temperature_c for p in settings.probes])
    fit = fit_line(raw, temps)
    settings.has_fit = True
    settings.slope, settings.intercept = fit.slope, fit.intercept
    settings.fit_r2, settings.fit_rmse_c, settings.fit_loo_rmse_c = fit.r2, fit.rmse_c, fit.loo_rmse_c
    used = [p for p in settings.probes if np.isfinite(p.raw)]
    for k, p in enumerate(used):
        p.residual_c = fit.residuals_c[k]
        p.outlier = k in fit.outliers
    chart_image(PLOT_IMAGE, plot_fit(raw, temps, fit))
    return fit


def apply_fit(scene, target):
    """Degrees C image from the raw one (both kept) and the review switched to it."""
    settings = scene.thermal
    if not settings.has_fit:
        raise InputError("fit the radiometric line first")
    raw = bpy.data.images.get(BAKED_IMAGE)
    if raw is None:
        raise InputError("there is no baked raw texture to convert")
    celsius = settings.slope * image_values(raw) + settings.intercept
    image = float_image(CELSIUS_IMAGE, celsius.astype(np.float32))
    finite = celsius[np.isfinite(celsius)]
    vmin, vmax = np.percentile(finite, [2, 98]) if finite.size else (0.0, 1.0)
    show_review(target, image, float(vmin), float(vmax), target.data.uv_layers.active.name)
    return image

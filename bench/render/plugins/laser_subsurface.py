"""``laser_subsurface``: laser next-event estimation plus a random walk inside translucent solids.

``laser_split`` does not trace media, and the laser is a delta light that only next-event
estimation can reach. This path tracer puts one homogeneous, isotropically scattering medium
inside every transmissive surface. Inside, it samples free flights (``t = -ln(1-u)/sigma_t``) and
isotropic scattering; at every surface hit (either side) it connects to the laser through the
surface BSDF, so light entering a block at the lit strip, scattering and leaving elsewhere is
found from the camera side (a connection from a medium point to the laser would cross the
refracting boundary, which NEE cannot do). Ambient light: paths escaping to the environment. No
Russian roulette: a path stops after ``max_depth`` events (at albedo 0.9, 0.9^32 ≈ 3 % is left).

==============  =====================================================================
Parameter       Meaning
==============  =====================================================================
max_depth       surface and medium events per path (default 32)
sigma_t         extinction coefficient of the medium (1/mm, default 1)
albedo          single-scattering albedo of the medium (default 0.9)
==============  =====================================================================

AOVs: ``laser``, ``ambient`` (radiance, W/(mm²·sr)). The primary output is their sum.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from bench.render.plugins.integrator import LaserIntegrator, Property


class LaserSubsurfaceIntegrator(LaserIntegrator):
    """Laser NEE at surfaces + free-flight random walk inside transmissive surfaces."""

    NAME = "laser_subsurface"
    PROPERTIES = (
        Property("max_depth", 32, at_least=1),
        Property("sigma_t", 1.0, above=0),
        Property("albedo", 0.9, at_least=0, at_most=1),
    )

    def sample(self, scene, sampler, ray, medium=None, active=True):
        from bench.render.plugins.laser_split import laser_lights, laser_next_event

        lasers = laser_lights(scene)
        env = scene.environment()
        ctx = mi.BSDFContext()
        laser = mi.Spectrum(0.0)
        ambient = mi.Spectrum(0.0)
        throughput = mi.Spectrum(1.0)
        inside = mi.Bool(False)
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        for _ in range(self.max_depth):
            si = scene.ray_intersect(ray, active)
            if env is not None:
                escaped = active & ~si.is_valid() & ~inside
                ambient += dr.select(escaped, throughput * env.eval(si, escaped), 0.0)
            t_free = -dr.log(1 - sampler.next_1d(active)) / self.sigma_t
            scatter = active & inside & (t_free < si.t)
            surface = active & si.is_valid() & ~scatter
            bsdf = si.bsdf(ray)
            laser += laser_next_event(scene, sampler, si, bsdf, lasers, throughput, surface)
            bs, weight = bsdf.sample(ctx, si, sampler.next_1d(surface), sampler.next_2d(surface), surface)
            d_scatter = mi.warp.square_to_uniform_sphere(sampler.next_2d(scatter))
            refracted = surface & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Transmission)
            surface_ray = si.spawn_ray(si.to_world(bs.wo))
            medium_ray = mi.Ray3f(ray.o + ray.d * t_free, d_scatter)
            ray = dr.select(scatter, medium_ray, surface_ray)
            throughput = dr.select(scatter, throughput * self.albedo, throughput)
            throughput = dr.select(surface, throughput * weight, throughput)
            inside = dr.select(refracted, ~inside, inside)
            active = scatter | (surface & (bs.pdf > 0))
        return laser + ambient, mi.Bool(True), [laser[0], ambient[0]]


def register() -> None:
    mi.register_integrator("laser_subsurface", lambda props: LaserSubsurfaceIntegrator(props))

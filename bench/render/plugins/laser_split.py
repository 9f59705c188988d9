"""``laser_split``: radiance split into laser-only and ambient-only parts in one pass.

The sensor model needs the two separately: speckle multiplies only the coherent laser light.
Laser light is gathered by next-event estimation toward every ``laser_sheet`` emitter (a delta
light, so it can never be hit by a sampled ray); ambient light is gathered by BSDF sampling toward
every other emitter (environment and area lights), which is the low-variance choice for the broad
ambient lights of a factory hall. With ``max_depth`` 1 this is direct lighting only; larger values
follow BSDF-sampled paths so interreflections (ghost lines in a glossy groove) appear.

==============  =====================================================================
Parameter       Meaning
==============  =====================================================================
max_depth       number of surface interactions with laser next-event estimation (default 1)
ambient         gather ambient light (default true; false skips the ambient pass)
laser           gather laser light (default true; false renders ambient only, e.g. for rows
                the laser cannot reach)
visibility_     when no shape emits (the ambient is the environment alone), end the last
shortcut        ambient bounce with a visibility test instead of a full intersection: the
                same estimate from the same random numbers, ~15 % faster (default true;
                false only to test that claim)
indirect_laser  gather laser light from the second surface interaction on only: the
                interreflected laser light alone, in one render (default false; the
                interreflection probe)
==============  =====================================================================

AOVs: ``laser``, ``ambient`` (radiance, W/(mm²·sr)). The primary output is their sum.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from bench.render.plugins.integrator import LaserIntegrator, Property


class LaserSplitIntegrator(LaserIntegrator):
    """Direct (or multi-bounce) integrator with separate laser and ambient AOVs."""

    NAME = "laser_split"
    PROPERTIES = (
        Property("max_depth", 1, at_least=1),
        Property("ambient", True, attr="gather_ambient"),
        Property("laser", True, attr="gather_laser"),
        Property("visibility_shortcut", True),
        Property("indirect_laser", False),
    )

    def sample(self, scene, sampler, ray, medium=None, active=True):
        lasers = laser_lights(scene) if self.gather_laser else []
        has_ambient = self.has_ambient(scene)
        laser = mi.Spectrum(0.0)
        throughput = mi.Spectrum(1.0)
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        si = scene.ray_intersect(ray, active)
        ambient = self.seen_directly(scene, si, active) if has_ambient else mi.Spectrum(0.0)
        active &= si.is_valid()
        for depth in range(self.max_depth):
            bsdf = si.bsdf(ray)
            if depth > 0 or not self.indirect_laser:
                laser += laser_next_event(scene, sampler, si, bsdf, lasers, throughput, active)
            if depth + 1 == self.max_depth:
                if has_ambient:
                    ambient += self.ambient_bounce(scene, sampler, si, bsdf, throughput, active)
                break
            ctx = mi.BSDFContext()
            bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
            active &= bs.pdf > 0
            ray = si.spawn_ray(si.to_world(bs.wo))
            throughput *= weight
            si_next = scene.ray_intersect(ray, active)
            if has_ambient:
                ambient += throughput * self.seen_directly(scene, si_next, active)
            active &= si_next.is_valid()
            si = si_next
        total = laser + ambient
        return total, mi.Bool(True), [laser[0], ambient[0]]

    def has_ambient(self, scene) -> bool:
        """True when ambient light is gathered and some emitter other than a laser exists."""
        return self.gather_ambient and len(scene.emitters()) > len(laser_lights(scene))

    def seen_directly(self, scene, si, active):
        """Ambient radiance along the ray that made ``si``: the emitter it hits (an area light), or
        the environment when it escapes."""
        ambient = mi.Spectrum(0.0)
        if not (self.visibility_shortcut and _environment_only(scene)):
            ambient += dr.select(active & si.is_valid(), si.emitter(scene).eval(si, active), 0.0)
        env = scene.environment()
        if env is not None:
            ambient += dr.select(active & ~si.is_valid(), env.eval(si, active), 0.0)
        return ambient

    def ambient_bounce(self, scene, sampler, si, bsdf, throughput, active):
        """Ambient light reaching the path at ``si`` along one BSDF-sampled direction (the last
        bounce), times ``throughput``; consumes one 1-D and one 2-D sample."""
        ctx = mi.BSDFContext()
        bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
        active = active & (bs.pdf > 0)
        ray = si.spawn_ray(si.to_world(bs.wo))
        throughput = throughput * weight
        if self.visibility_shortcut and _environment_only(scene):
            # No emissive shape: only the environment can be reached, so a visibility test (no
            # surface interaction to build) gives the same estimate.
            escaped = active & ~scene.ray_test(ray, active)
            return dr.select(escaped, throughput * _environment_radiance(scene, ray, escaped), 0.0)
        return throughput * self.seen_directly(scene, scene.ray_intersect(ray, active), active)


def _environment_only(scene) -> bool:
    """True when every ambient emitter is the environment (no area light on a shape)."""
    ambient = len(scene.emitters()) - len(laser_lights(scene))
    return ambient == (scene.environment() is not None)


def _environment_radiance(scene, ray, active):
    """Radiance of the environment seen along ``ray`` (zero without an environment)."""
    env = scene.environment()
    if env is None:
        return mi.Spectrum(0.0)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = -ray.d
    si.p = ray.o
    return env.eval(si, active)


def laser_lights(scene) -> list:
    """The scene's ``laser_sheet`` emitters."""
    from bench.render.plugins.laser_sheet import LaserSheet

    return [e for e in scene.emitters() if isinstance(e, LaserSheet)]


def laser_next_event(scene, sampler, si, bsdf, lasers, throughput, active):
    """Laser light reflected at ``si`` toward the path: irradiance × BSDF × visibility, summed
    over the lasers (a delta light: next-event estimation is the only way to reach it)."""
    ctx = mi.BSDFContext()
    total = mi.Spectrum(0.0)
    for emitter in lasers:
        ds, irradiance = emitter.sample_direction(si, sampler.next_2d(active), active)
        lit = active & (irradiance[0] > 0)
        value = bsdf.eval(ctx, si, si.to_local(ds.d), lit)
        visible = lit & ~scene.ray_test(si.spawn_ray_to(ds.p), lit)
        total += dr.select(visible, throughput * value * irradiance, 0.0)
    return total


def register() -> None:
    mi.register_integrator("laser_split", lambda props: LaserSplitIntegrator(props))

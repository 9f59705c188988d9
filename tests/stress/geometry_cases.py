"""A tiny scene for the geometry extremes: a 64x48 Scheimpflug camera, one laser sheet, a plane."""

W, H = 64, 48


def tiny_scene(mi, camera_origin, laser_origin, laser_target, laser_up, shapes=None, camera_up=(0, 1, 0)):
    """A 64x48 Scheimpflug camera looking at the origin, one laser sheet, a 600 mm plane z = 0."""
    from bench.model.camera_model import look_at

    T = mi.ScalarTransform4f
    objects = {"plane": {"type": "rectangle", "to_world": T().scale(300), "bsdf": {"type": "diffuse"}}}
    objects.update(shapes or {})
    return mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "laser_split"},
            "sensor": {
                "type": "scheimpflug",
                "to_world": T(look_at(camera_origin, (0, 0, 0), camera_up)),
                "focal_length": 8.0,
                "pixel_pitch": 20.0,
                "film": {"type": "hdrfilm", "width": W, "height": H, "pixel_format": "luminance"},
                "sampler": {"type": "independent", "sample_count": 4},
            },
            "laser": {
                "type": "laser_sheet",
                "to_world": T(look_at(laser_origin, laser_target, laser_up)),
                "power": 0.01,
                "fan_angle": 40.0,
            },
            **objects,
        }
    )


def tiny_truth(mi, scene):
    from bench.render import truth

    cam = scene.sensors()[0].camera_model()
    geometry = [e.geometry() for e in scene.emitters()][0]
    return cam, geometry, truth.compute_truth(scene, cam, geometry)

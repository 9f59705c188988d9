"""Render layer (Mitsuba): variant choice, scene loading and parts, the plugins, radiance rendering,
ray-cast truth. Imports the model layer and the leaves; Mitsuba is imported lazily, inside functions."""

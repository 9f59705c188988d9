<?xml version="1.0" encoding="utf-8"?>
<!--
  Glossy V-groove, authored as plain Mitsuba 3 XML (the same scene as ghost_corner.py).

  The profile target's laser and Scheimpflug camera look at a 90-degree V-groove (45-degree flanks
  from x = -40 to 0 and 0 to +40 mm, bottom at z = 10 mm, rim at z = 50 mm) in a glossy metal
  block: diffuse base (albedo 0.5) blended with a GGX aluminium lobe (weight $gloss_weight, alpha
  $gloss_alpha). laser_split follows one interreflection (max_depth 2), so the mirrored laser
  light paints a ghost line; the ground truth is the direct line only. Units: mm. Meshes:
  trimesh, written by ghost_corner.write_meshes().
-->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="seed" value="0"/>
    <default name="exposure_time_us" value="1102"/>
    <default name="laser_power" value="0.01"/>
    <default name="speckle_contrast" value="0.1"/>
    <default name="ambient_radiance" value="6.23e-07"/>
    <default name="f_number" value="4"/>
    <default name="gloss_weight" value="0.5"/>
    <default name="gloss_alpha" value="0.05"/>
    <default name="max_depth" value="2"/>

    <integrator type="laser_split">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="scheimpflug">
        <transform name="to_world">
            <matrix value="-1 0 0 0 0 0.962773399255 0.270309788367 -92.8954320594 0 0.270309788367 -0.962773399255 496.382351321 0 0 0 1"/>
        </transform>
        <float name="focal_length" value="8"/>
        <float name="f_number" value="$f_number"/>
        <float name="focus_distance" value="384.505742639"/>
        <float name="tilt" value="3.22135832999"/>
        <float name="pixel_pitch" value="6"/>
        <!-- Sensor electronics, read by bench.sensor -->
        <float name="exposure_time_us" value="$exposure_time_us"/>
        <float name="quantum_efficiency" value="0.6"/>
        <float name="full_well_e" value="10000"/>
        <float name="read_noise_e" value="5"/>
        <integer name="bits" value="8"/>
        <float name="speckle_contrast" value="$speckle_contrast"/>
        <film type="hdrfilm">
            <integer name="width" value="640"/>
            <integer name="height" value="480"/>
            <string name="pixel_format" value="luminance"/>
            <rfilter type="box"/>
        </film>
        <sampler type="multijitter">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="$seed"/>
        </sampler>
    </sensor>

    <emitter type="laser_sheet">
        <transform name="to_world">
            <matrix value="-0.978147600734 0 0.207911690818 -115 -0.0181206978391 0.996194698092 -0.0852511806588 39.3698985867 -0.207120524064 -0.0871557427477 -0.974425453802 450 0 0 0 1"/>
        </transform>
        <float name="power" value="$laser_power"/>
        <float name="fan_angle" value="60"/>
        <float name="waist" value="1.2"/>
        <float name="waist_distance" value="450"/>
        <float name="wavelength" value="660"/>
    </emitter>

    <emitter type="constant">
        <spectrum name="radiance" value="$ambient_radiance"/>
    </emitter>

    <!-- Shapes whose id contains "belt" stay put during a scan; the others ride the belt along +y. -->
    <shape type="ply" id="belt">
        <string name="filename" value="meshes/ghost_corner_belt.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.5"/>
        </bsdf>
    </shape>

    <shape type="ply" id="groove_left">
        <string name="filename" value="meshes/ghost_corner_groove_left.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="roughconductor">
                <string name="material" value="Al"/>
                <string name="distribution" value="ggx"/>
                <float name="alpha" value="$gloss_alpha"/>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="groove_right">
        <string name="filename" value="meshes/ghost_corner_groove_right.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="roughconductor">
                <string name="material" value="Al"/>
                <string name="distribution" value="ggx"/>
                <float name="alpha" value="$gloss_alpha"/>
            </bsdf>
        </bsdf>
    </shape>
</scene>

<?xml version="1.0" encoding="utf-8"?>
<!--
  Profile target seen by an untilted camera, authored as plain Mitsuba 3 XML (the same scene as
  profile_target_untilted.py): exactly profile_target.xml (it shares its meshes) except that the
  sensor's default tilt is 0 instead of the Scheimpflug tilt 3.22135832999 deg, so the laser sheet
  is in focus only where it crosses the optical axis.

  A conveyor belt carries a triangular prism 50 mm tall (apex rounded, r = 20 mm, glossy) and a
  circular-arc bump 30 mm tall (matte, darker), long axes along the scan direction y. A 10 mW, 660 nm
  line laser strikes from above at a slant; a Scheimpflug camera (f = 8 mm, F/4, 6 um pixels,
  640x480) looks down from the other side. Units: mm. World: x along the laser line, y scan
  direction, z up, belt top z = 0. Meshes: trimesh, written by profile_target.write_meshes().

  After `import bench` (which registers laser_sheet, scheimpflug and laser_split),
  mitsuba.load_file("scenes/profile_target.xml") loads it; `laserbench render` renders it.
-->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="seed" value="0"/>
    <default name="exposure_time_us" value="1102"/>
    <default name="laser_power" value="0.01"/>
    <default name="speckle_contrast" value="0.1"/>
    <default name="ambient_radiance" value="6.23e-7"/>
    <default name="f_number" value="4"/>
    <!-- Untilted: the Scheimpflug condition switched off (profile_target.xml: 3.22135832999). -->
    <default name="tilt" value="0"/>

    <integrator type="laser_split">
        <integer name="max_depth" value="1"/>
    </integrator>

    <sensor type="scheimpflug">
        <transform name="to_world">
            <matrix value="-1 0 0 0 0 0.962773399255 0.270309788367 -92.8954320594 0 0.270309788367 -0.962773399255 496.382351321 0 0 0 1"/>
        </transform>
        <float name="focal_length" value="8"/>
        <float name="f_number" value="$f_number"/>
        <float name="focus_distance" value="384.505742639"/>
        <float name="tilt" value="$tilt"/>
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
        <string name="filename" value="meshes/profile_target_belt.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.5"/>
        </bsdf>
    </shape>

    <shape type="ply" id="prism">
        <string name="filename" value="meshes/profile_target_prism.ply"/>
        <boolean name="face_normals" value="true"/>
        <!-- Glossy paint: 70 % diffuse, 30 % aluminium GGX lobe (alpha 0.15). -->
        <bsdf type="blendbsdf">
            <float name="weight" value="0.3"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="roughconductor">
                <string name="material" value="Al"/>
                <string name="distribution" value="ggx"/>
                <float name="alpha" value="0.15"/>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="bump">
        <string name="filename" value="meshes/profile_target_bump.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.42"/>
        </bsdf>
    </shape>
</scene>

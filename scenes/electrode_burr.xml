<?xml version="1.0" encoding="utf-8"?>
<!--
  Electrode foil edges with burrs, authored as plain Mitsuba 3 XML (the same scene as
  electrode_burr.py).

  Four copper foil strips (2.0 mm wide, 100 um thick, 0.4 mm apart, along y) on a matte belt
  (albedo 0.2); the right cut edge of each carries a rounded burr ridge 20, 40, 60, 80 um tall.
  Foil: (1 - $gloss_weight) diffuse (albedo 0.5) + $gloss_weight x [(1 - $specular_weight) black +
  $specular_weight GGX copper, alpha $gloss_alpha]. High magnification: f = 50 mm at 180 mm,
  15.6 um/px; the Scheimpflug tilt focuses the laser sheet. Unlike the Python scene, the XML does
  not check specular_weight in [0, 1] (blendbsdf clamps weights). Units: mm. Meshes: trimesh,
  written by electrode_burr.write_meshes().
-->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="seed" value="0"/>
    <default name="exposure_time_us" value="130"/>
    <default name="laser_power" value="0.001"/>
    <default name="speckle_contrast" value="0.1"/>
    <default name="ambient_radiance" value="2e-07"/>
    <default name="f_number" value="8"/>
    <default name="gloss_weight" value="0.9"/>
    <default name="gloss_alpha" value="0.03"/>
    <default name="specular_weight" value="1"/>

    <integrator type="laser_split">
        <integer name="max_depth" value="1"/>
    </integrator>

    <sensor type="scheimpflug">
        <transform name="to_world">
            <matrix value="-1 0 0 0 0 0.866025403784 0.5 -90 0 0.5 -0.866025403784 155.984572681 0 0 0 1"/>
        </transform>
        <float name="focal_length" value="50"/>
        <float name="f_number" value="$f_number"/>
        <float name="focus_distance" value="180"/>
        <float name="tilt" value="12.5198297972"/>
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
            <matrix value="-0.939692620786 0 -0.342020143326 51.3030214989 0.171010071663 0.866025403784 -0.469846310393 70.4769465589 0.296198132726 -0.5 -0.813797681349 122.169652202 0 0 0 1"/>
        </transform>
        <float name="power" value="$laser_power"/>
        <float name="fan_angle" value="6"/>
        <float name="waist" value="0.03"/>
        <float name="waist_distance" value="150"/>
        <float name="wavelength" value="660"/>
    </emitter>

    <emitter type="constant">
        <spectrum name="radiance" value="$ambient_radiance"/>
    </emitter>

    <!-- Shapes whose id contains "belt" stay put during a scan; the others ride the belt along +y. -->
    <shape type="ply" id="belt">
        <string name="filename" value="meshes/electrode_burr_belt.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.2"/>
        </bsdf>
    </shape>

    <shape type="ply" id="foil0">
        <string name="filename" value="meshes/electrode_burr_foil0.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="burr0">
        <string name="filename" value="meshes/electrode_burr_burr0.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="foil1">
        <string name="filename" value="meshes/electrode_burr_foil1.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="burr1">
        <string name="filename" value="meshes/electrode_burr_burr1.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="foil2">
        <string name="filename" value="meshes/electrode_burr_foil2.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="burr2">
        <string name="filename" value="meshes/electrode_burr_burr2.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="foil3">
        <string name="filename" value="meshes/electrode_burr_foil3.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>

    <shape type="ply" id="burr3">
        <string name="filename" value="meshes/electrode_burr_burr3.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="blendbsdf">
            <float name="weight" value="$gloss_weight"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="0.5"/>
            </bsdf>
            <bsdf type="blendbsdf">
                <float name="weight" value="$specular_weight"/>
                <bsdf type="diffuse">
                    <spectrum name="reflectance" value="0"/>
                </bsdf>
                <bsdf type="roughconductor">
                    <string name="material" value="Cu"/>
                    <string name="distribution" value="ggx"/>
                    <float name="alpha" value="$gloss_alpha"/>
                </bsdf>
            </bsdf>
        </bsdf>
    </shape>
</scene>

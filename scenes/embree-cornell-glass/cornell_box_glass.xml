<scene version="3.0.0">
    <!-- Mitsuba 3 twin of cornell_box_glass.obj/.mtl/.toml (same triangles, same winding):
         ../../../shared/peers/cornell-embree/scene_mitsuba.xml (Embree's tutorial box, its
         point light and camera) plus the mirror block and the glass sphere. Mitsuba's OBJ
         loader ignores o/usemtl, so mitsuba/geometry holds one OBJ per material: white, green
         and red copied from the peers' folder, mirror and glass written by
         `python3 generate.py --mitsuba mitsuba`. Run from this directory:
           mitsuba -m llvm_ad_rgb -Dspp=256 -Dmax_depth=8 -Dseed=0 -o out.exr cornell_box_glass.xml
         Mitsuba's max_depth counts segments: max_depth 8 = fastpt max-depth 7.
         Walls two-sided diffuse (fastpt's surfaces are two-sided). Mirror (MTL illum 3, Kd 0,
         Ks 1): conductor with material="none", reflectance exactly 1; one-sided, which is fine
         for the closed, outward-wound block. Glass (illum 7, Ni 1.5): dielectric int_ior 1.5,
         ext_ior 1; the sphere uses its vertex normals (face_normals false). -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="8"/>
    <default name="seed" value="0"/>
    <default name="res" value="512"/>
    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
        <integer name="rr_depth" value="5"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="37"/>
        <string name="fov_axis" value="y"/>
        <float name="near_clip" value="1"/>
        <float name="far_clip" value="100000"/>
        <transform name="to_world">
            <lookat origin="278, 273, -800" target="278, 273, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="$seed"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <emitter type="point">
        <point name="position" x="213" y="300" z="227"/>
        <rgb name="intensity" value="100000, 100000, 100000"/>
    </emitter>
    <bsdf type="twosided" id="white">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="1, 1, 1"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="green">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0, 1, 0"/>
        </bsdf>
    </bsdf>
    <bsdf type="twosided" id="red">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="1, 0, 0"/>
        </bsdf>
    </bsdf>
    <bsdf type="conductor" id="mirror">
        <string name="material" value="none"/>
    </bsdf>
    <bsdf type="dielectric" id="glass">
        <float name="int_ior" value="1.5"/>
        <float name="ext_ior" value="1"/>
    </bsdf>
    <shape type="obj">
        <string name="filename" value="mitsuba/geometry/cornell_white.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="white"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="mitsuba/geometry/cornell_green.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="green"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="mitsuba/geometry/cornell_red.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="red"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="mitsuba/geometry/cornell_mirror.obj"/>
        <boolean name="face_normals" value="true"/>
        <ref id="mirror"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="mitsuba/geometry/cornell_glass.obj"/>
        <boolean name="face_normals" value="false"/>
        <ref id="glass"/>
    </shape>
</scene>

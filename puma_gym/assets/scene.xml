<!--
  puma-gym scene: the PUMA 560 (puma560.xml), a floor under the pedestal, lights, the
  "overview" camera and the thesis's spherical obstacle.
  World frame = thesis base frame 0 (shoulder height); the floor is 0.66 m below it.
  The obstacle is a mocap body so the environment can move it at run time
  (MujocoPlant.set_obstacle); its geom never collides (contype = conaffinity = 0) and only
  serves distance queries (mj_geomDistance) and rendering. Position and radius below equal
  params.OBSTACLE_CENTRE and params.OBSTACLE_RADIUS (tested).
  The desired path is drawn at render time as user geoms in the mjvScene
  (mujoco.Renderer(model, max_geom=...) reserves room for them; see README.md).
-->
<mujoco model="puma560 scene">
  <include file="puma560.xml"/>

  <statistic center="-0.05 -0.25 -0.1" extent="1.1"/>

  <visual>
    <headlight diffuse="0.55 0.55 0.55" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-60" elevation="-20" offwidth="640" offheight="480"/>
    <!-- shadow map size and offscreen multisampling are set by the renderer
         (rendering.RenderQuality: "fast" by default, "pretty" = 4096 px, 4 samples) -->
  </visual>

  <asset>
    <!-- 64 x 6*64 texels: a smooth gradient needs no more (the texture filter interpolates),
         and the texture is part of every pickled model and data (512 x 3072 made a pickled
         env 10 MB, this 0.9 MB) -->
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="64"
             height="384"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
    <material name="obstacle" rgba="0.85 0.25 0.15 0.55" specular="0.3"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.8 -1.2 2.0" dir="-0.3 0.45 -0.85" directional="true"/>
    <light name="fill" pos="-1.0 1.0 1.5" dir="0.45 -0.45 -0.75" directional="true"
           diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.66" size="0 0 0.05" material="groundplane"
          contype="0" conaffinity="0"/>
    <camera name="overview" mode="fixed" pos="1.35 -1.65 0.5"
            xyaxes="0.7194 0.6946 0 -0.2220 0.2300 0.9475" fovy="45"/>

    <!-- thesis obstacle: centre params.OBSTACLE_CENTRE (base frame), radius
         params.OBSTACLE_RADIUS -->
    <body name="obstacle_body" mocap="true" pos="-0.25 -0.5 -0.4">
      <geom name="obstacle" type="sphere" size="0.1" material="obstacle" contype="0"
            conaffinity="0" group="0"/>
    </body>
  </worldbody>
</mujoco>

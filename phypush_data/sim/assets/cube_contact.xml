<!-- 15 cm cube, free joint, real box-table contact. Uniform mass distribution: the inertia comes
     from the geom (solid box). mass and friction are placeholders replaced per push (scene.py
     writes body_mass, body_inertia = m a²/6 and the geom's sliding friction μ).
     priority 1 > table 0: box-table contacts use exactly this geom's friction, solref, solimp.
     condim 3: sliding friction only (no torsional/rolling terms to blur the Coulomb law).
     solimp 0.3 (impedance at zero penetration, default 0.9): MuJoCo's convex contact model makes
     a sliding contact separate at about μ·v_slip, so with the default a pushed cube hops on the
     table (contact lost in many 2 ms steps, normal force swinging ±20 % of m g) and re-engaging
     corners stick for a step, which breaks F_fric = μ F_norm by up to 10 % per sample. A contact
     that is soft at first touch absorbs the separation: the cube stays seated (0.56 mm deep at
     rest), and per 10 ms sample F_fric/(μ F_norm) = 1 within 0.2 % in sliding (measured over
     both scenes and the corners of the (m, μ) range). -->
<mujoco>
  <worldbody>
    <body name="cube" pos="0.47 0 0.075">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="0.075 0.075 0.075" mass="1" friction="0.4 0 0"
            condim="3" priority="1" solref="0.02 1" solimp="0.3 0.95 0.001"
            contype="3" conaffinity="3" rgba="0.2 0.5 0.9 1"/>
    </body>
  </worldbody>
  <sensor>
    <!-- geom1 = table, geom2 = cube: the force reported is the table's force ON the cube, summed
         over all contact points (reduce="netforce"), in the world frame. -->
    <contact name="table_on_cube" geom1="table" geom2="cube" num="1" data="found force"
             reduce="netforce"/>
  </sensor>
</mujoco>

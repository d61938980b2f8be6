<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Latch" guid="{5d1f3a52-8a0e-4c4b-9d7e-3b1e2c6f7a01}"
  description="x' = s with s = sign(u) switched in event mode, z = u (tests)"
  numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Latch" canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="1"/>
    </ScalarVariable>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact">
      <Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" initial="calculated">
      <Real derivative="2"/>
    </ScalarVariable>
    <ScalarVariable name="s" valueReference="3" causality="local" variability="discrete" initial="exact">
      <Real start="1"/>
    </ScalarVariable>
    <ScalarVariable name="updates" valueReference="4" causality="local" variability="discrete" initial="exact">
      <Real start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
    <Derivatives><Unknown index="3" dependencies=""/></Derivatives>
    <InitialUnknowns><Unknown index="3" dependencies=""/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>

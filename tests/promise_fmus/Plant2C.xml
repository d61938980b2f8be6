<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Plant2C" guid="{5b0f3c1e-21a0-4c1b-9d2e-000000000021}"
  description="x' = -a x + u, exact over a step with u held; discards steps longer than h_discard"
  generationTool="bridgelift tests" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Plant2C" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="a" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="h_discard" valueReference="4" causality="parameter" variability="fixed" initial="exact"><Real start="1e9"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
    <InitialUnknowns><Unknown index="2" dependencies="4"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>

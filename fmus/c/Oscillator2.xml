<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Oscillator2"
  description="Mass 2 of the linear two-mass oscillator and the coupling: F = c12 (x2 - x1) + d12 (v2 - v1), x2' = v2, v2' = (-c2 x2 - d2 v2 - F) / m2"
  generationTool="bridgelift fmus/cbuild.py"
  guid="@GUID@"
  numberOfEventIndicators="0">

  <ModelExchange modelIdentifier="Oscillator2" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>

  <CoSimulation modelIdentifier="Oscillator2" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logStatusError" description="Errors"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="1e-3"/>

  <ModelVariables>
    <!-- 1 --><ScalarVariable name="x2" valueReference="0" description="position of mass 2" causality="output" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x2)" valueReference="1" causality="local" variability="continuous" initial="calculated"><Real unit="m/s" derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v2" valueReference="2" description="velocity of mass 2" causality="output" variability="continuous" initial="calculated"><Real unit="m/s"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v2)" valueReference="3" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="x1" valueReference="4" description="position of mass 1" causality="input" variability="continuous"><Real unit="m" start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="v1" valueReference="5" description="velocity of mass 1" causality="input" variability="continuous"><Real unit="m/s" start="0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="F" valueReference="6" description="coupling force on mass 1 (minus that on mass 2)" causality="output" variability="continuous" initial="calculated"><Real unit="N"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="m2" valueReference="7" description="mass 2" causality="parameter" variability="fixed" initial="exact"><Real unit="kg" start="1"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="c2" valueReference="8" description="stiffness of the spring to the ground" causality="parameter" variability="fixed" initial="exact"><Real unit="N/m" start="10"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="d2" valueReference="9" description="damping of the damper to the ground" causality="parameter" variability="fixed" initial="exact"><Real unit="N.s/m" start="0.1"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="c12" valueReference="10" description="stiffness of the coupling spring" causality="parameter" variability="fixed" initial="exact"><Real unit="N/m" start="100"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="d12" valueReference="11" description="damping of the coupling damper" causality="parameter" variability="fixed" initial="exact"><Real unit="N.s/m" start="1"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="x2_0" valueReference="12" description="initial position of mass 2" causality="parameter" variability="fixed" initial="exact"><Real unit="m" start="0"/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="v2_0" valueReference="13" description="initial velocity of mass 2" causality="parameter" variability="fixed" initial="exact"><Real unit="m/s" start="0"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="7" dependencies="1 3 5 6"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5 6"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="1" dependencies="13"/>
      <Unknown index="2" dependencies="14"/>
      <Unknown index="3" dependencies="14"/>
      <Unknown index="4" dependencies="5 6 8 9 10 11 12 13 14"/>
      <Unknown index="7" dependencies="5 6 11 12 13 14"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>

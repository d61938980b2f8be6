<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Oscillator1"
  description="Mass 1 of the linear two-mass oscillator: x1' = v1, v1' = (-c1 x1 - d1 v1 + F) / m1"
  generationTool="bridgelift fmus/cbuild.py"
  guid="@GUID@"
  numberOfEventIndicators="0">

  <ModelExchange modelIdentifier="Oscillator1" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"/>

  <CoSimulation modelIdentifier="Oscillator1" canHandleVariableCommunicationStepSize="true"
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
    <!-- 1 --><ScalarVariable name="x1" valueReference="0" description="position of mass 1" causality="output" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="der(x1)" valueReference="1" causality="local" variability="continuous" initial="calculated"><Real unit="m/s" derivative="1"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v1" valueReference="2" description="velocity of mass 1" causality="output" variability="continuous" initial="calculated"><Real unit="m/s"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="der(v1)" valueReference="3" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="3"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="F" valueReference="4" description="coupling force on mass 1" causality="input" variability="continuous"><Real unit="N" start="0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="m1" valueReference="5" description="mass 1" causality="parameter" variability="fixed" initial="exact"><Real unit="kg" start="1"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="c1" valueReference="6" description="stiffness of the spring to the ground" causality="parameter" variability="fixed" initial="exact"><Real unit="N/m" start="10"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="d1" valueReference="7" description="damping of the damper to the ground" causality="parameter" variability="fixed" initial="exact"><Real unit="N.s/m" start="0.1"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="x1_0" valueReference="8" description="initial position of mass 1" causality="parameter" variability="fixed" initial="exact"><Real unit="m" start="0.1"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="v1_0" valueReference="9" description="initial velocity of mass 1" causality="parameter" variability="fixed" initial="exact"><Real unit="m/s" start="0"/></ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="1" dependencies="9"/>
      <Unknown index="2" dependencies="10"/>
      <Unknown index="3" dependencies="10"/>
      <Unknown index="4" dependencies="5 6 7 8 9 10"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>

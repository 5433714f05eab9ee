<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Lag3" instantiationToken="{6a1c2f3e-0b7d-4c1e-9a53-3f0d5e8b2a71}"
  description="first-order lag T x' = k (u + bias) - x, exact zero-order-hold step"
  generationTool="cosim tests (hand-written C)" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="0"/>
    <Float64 name="x" valueReference="2" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="T" valueReference="3" causality="parameter" variability="fixed" start="0.5" unit="s"/>
    <Float64 name="k" valueReference="4" causality="parameter" variability="fixed" start="2"/>
    <Float64 name="x0" valueReference="5" causality="parameter" variability="fixed" start="0"/>
    <Float32 name="y32" valueReference="6" causality="output" variability="continuous" initial="calculated"/>
    <Int32 name="steps" valueReference="7" causality="output" variability="discrete" initial="calculated"/>
    <Int64 name="offset" valueReference="8" causality="parameter" variability="fixed" start="0"/>
    <Int64 name="total" valueReference="9" causality="output" variability="discrete" initial="calculated"/>
    <Boolean name="above" valueReference="10" causality="output" variability="discrete" initial="calculated"/>
    <Float64 name="threshold" valueReference="11" causality="parameter" variability="fixed" start="0.5"/>
    <Float64 name="stop_time" valueReference="12" causality="parameter" variability="fixed" start="-1" unit="s"/>
    <Float64 name="fail_time" valueReference="13" causality="parameter" variability="fixed" start="-1" unit="s"/>
    <String name="label" valueReference="14" causality="parameter" variability="fixed">
      <Start value="lag"/>
    </String>
    <Int32 name="bias" valueReference="15" causality="input" variability="discrete" start="0"/>
    <Boolean name="hold" valueReference="16" causality="input" variability="discrete" start="false"/>
    <Float64 name="vec" valueReference="17" causality="output" variability="continuous" initial="calculated">
      <Dimension start="2"/>
    </Float64>
    <Boolean name="stop_discard" valueReference="18" causality="parameter" variability="fixed" start="false"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <Output valueReference="6" dependencies=""/>
    <Output valueReference="7" dependencies=""/>
    <Output valueReference="9" dependencies=""/>
    <Output valueReference="10" dependencies=""/>
    <Output valueReference="17" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>

<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Types3" instantiationToken="{3f9e1c2a-7d4b-4e8a-b1c6-5a2d9e0f7b13}"
  description="an output of every FMI 3.0 type fmpy records or leaves out"
  generationTool="cosim tests (hand-written C)" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="Types3" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <EnumerationType name="Mode">
      <Item name="off" value="1"/>
      <Item name="slow" value="2"/>
      <Item name="fast" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <String name="s_out" valueReference="1" causality="output" variability="discrete" initial="calculated"/>
    <Binary name="bin" valueReference="2" causality="output" variability="discrete" initial="calculated"/>
    <Float64 name="vec" valueReference="3" causality="output" variability="continuous" initial="calculated">
      <Dimension start="3"/>
    </Float64>
    <Float32 name="f32" valueReference="5" causality="output" variability="continuous" initial="calculated"/>
    <Int8 name="i8" valueReference="6" causality="output" variability="discrete" initial="calculated"/>
    <UInt8 name="u8" valueReference="7" causality="output" variability="discrete" initial="calculated"/>
    <Int16 name="i16" valueReference="8" causality="output" variability="discrete" initial="calculated"/>
    <UInt16 name="u16" valueReference="9" causality="output" variability="discrete" initial="calculated"/>
    <Int32 name="i32" valueReference="10" causality="output" variability="discrete" initial="calculated"/>
    <UInt32 name="u32" valueReference="11" causality="output" variability="discrete" initial="calculated"/>
    <Int64 name="i64" valueReference="12" causality="output" variability="discrete" initial="calculated"/>
    <UInt64 name="u64" valueReference="13" causality="output" variability="discrete" initial="calculated"/>
    <Boolean name="b" valueReference="14" causality="output" variability="discrete" initial="calculated"/>
    <Enumeration name="e" declaredType="Mode" valueReference="15" causality="output" variability="discrete" initial="calculated"/>
    <String name="s_in" valueReference="20" causality="input" variability="discrete">
      <Start value="hi"/>
    </String>
    <Float64 name="u2" valueReference="21" causality="input" variability="continuous" start="1 2">
      <Dimension start="2"/>
    </Float64>
    <Float32 name="f32_in" valueReference="22" causality="input" variability="continuous" start="0.1"/>
    <Int32 name="i_in" valueReference="23" causality="input" variability="discrete" start="0"/>
    <Boolean name="b_in" valueReference="24" causality="input" variability="discrete" start="false"/>
    <Enumeration name="e_in" declaredType="Mode" valueReference="25" causality="input" variability="discrete" start="1"/>
    <Float64 name="gains" valueReference="26" causality="parameter" variability="fixed" start="1 1">
      <Dimension start="2"/>
    </Float64>
    <Int32 name="stop_n" valueReference="30" causality="parameter" variability="fixed" start="-1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies=""/>
    <Output valueReference="2" dependencies=""/>
    <Output valueReference="3" dependencies=""/>
    <Output valueReference="5" dependencies=""/>
    <Output valueReference="6" dependencies=""/>
    <Output valueReference="7" dependencies=""/>
    <Output valueReference="8" dependencies=""/>
    <Output valueReference="9" dependencies=""/>
    <Output valueReference="10" dependencies=""/>
    <Output valueReference="11" dependencies=""/>
    <Output valueReference="12" dependencies=""/>
    <Output valueReference="13" dependencies=""/>
    <Output valueReference="14" dependencies=""/>
    <Output valueReference="15" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>

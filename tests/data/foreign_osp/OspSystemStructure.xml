<?xml version="1.0" encoding="UTF-8"?>
<!--
  A hand-written OspSystemStructure.xml (libcosim's format, not cosim's
  exporter): some VariableConnections list the input first (libcosim orders
  them by causality), the actuator force is an OSP Sum function, the foam
  position a LinearTransformation, parameters are InitialValues, and the
  foam/joint exchange is a power bond. The FMUs are copied beside this file
  by tests/test_import.py. Same network as ../foreign_ssp, with the Sum
  as a function (no extra delay) instead of a summing FMU.
-->
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <EndTime>0.3</EndTime>
  <BaseStepSize>0.0005</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="hand" source="Operator.fmu" stepSize="0.001">
      <InitialValues>
        <InitialValue variable="trajectory"><String value="sine"/></InitialValue>
        <InitialValue variable="amplitude"><Real value="0.01"/></InitialValue>
        <InitialValue variable="period"><Real value="0.4"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="pd" source="TeleopController.fmu" stepSize="0.0005">
      <InitialValues>
        <InitialValue variable="K"><Real value="2000"/></InitialValue>
        <InitialValue variable="B"><Real value="10"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="comp" source="FrictionCompensator.fmu"/>
    <Simulator name="joint" source="TendonJoint.fmu" stepSize="0.0005"/>
    <Simulator name="foam" source="Environment.fmu">
      <InitialValues>
        <InitialValue variable="model"><String value="hunt_crossley"/></InitialValue>
      </InitialValues>
    </Simulator>
  </Simulators>
  <Functions>
    <LinearTransformation name="wall_shift" factor="1.0" offset="0.004"/>
    <Sum name="actuator_force" inputCount="2"/>
  </Functions>
  <Connections>
    <VariableConnection>
      <Variable simulator="pd" name="x_m"/>
      <Variable simulator="hand" name="x_ref"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="hand" name="v_ref"/>
      <Variable simulator="pd" name="v_m"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="pd" name="x_s"/>
      <Variable simulator="joint" name="q1"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="joint" name="v1"/>
      <Variable simulator="pd" name="v_s"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="joint" name="q1"/>
      <Variable simulator="comp" name="q"/>
    </VariableConnection>
    <VariableConnection powerBond="contact">
      <Variable simulator="joint" name="v2" causality="output"/>
      <Variable simulator="foam" name="v" causality="input"/>
    </VariableConnection>
    <VariableConnection powerBond="contact">
      <Variable simulator="joint" name="f_e" causality="input"/>
      <Variable simulator="foam" name="f_e" causality="output"/>
    </VariableConnection>
    <SignalConnection>
      <Variable simulator="pd" name="f_s"/>
      <Signal function="actuator_force" name="in[0]"/>
    </SignalConnection>
    <SignalConnection>
      <Variable simulator="comp" name="f_comp"/>
      <Signal function="actuator_force" name="in[1]"/>
    </SignalConnection>
    <SignalConnection>
      <Signal function="actuator_force" name="out"/>
      <Variable simulator="joint" name="f_a"/>
    </SignalConnection>
    <SignalConnection>
      <Variable simulator="joint" name="q2"/>
      <Signal function="wall_shift" name="in"/>
    </SignalConnection>
    <SignalConnection>
      <Signal function="wall_shift" name="out"/>
      <Variable simulator="foam" name="x"/>
    </SignalConnection>
  </Connections>
</OspSystemStructure>

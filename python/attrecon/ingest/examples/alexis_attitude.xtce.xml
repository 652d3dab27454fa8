<?xml version="1.0" encoding="UTF-8"?>
<!--
  An ALEXIS-like attitude packet: one frame of the attitude sensors, sent once per sample.
  A CCSDS space packet (primary header, then the on-board time as the secondary header), the
  fine sun sensor's two angles, the magnetometer's counts, up to four infrared horizon edges
  with the on-board clock latched at each, a coil command with the time it took effect, and a
  CRC-16 over the whole packet (the CCSDS packet error control). The layout and calibrations
  are attrecon's example, not a flown format. Frame layout, 68 octets:

    primary header 6 | on-board time 7 | flags 1 | sun 4 | magnetometer 6 |
    horizon edges 4 x 7.25 | coil 13 | CRC 2
-->
<xtce:SpaceSystem xmlns:xtce="http://www.omg.org/spec/XTCE/20180204" name="ALEXIS_LIKE">
  <xtce:Header date="2024-01-01" version="1.0" validationStatus="Working"/>
  <xtce:TelemetryMetaData>
    <xtce:ParameterTypeSet>
      <xtce:IntegerParameterType name="UINT1" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="1" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT2" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="2" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT3" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="3" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT5" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="5" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT11" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="11" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT14" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="14" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:IntegerParameterType name="UINT16" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <!-- On-board time: whole seconds of the spacecraft clock, and the fraction in 2^-24 s. -->
      <xtce:IntegerParameterType name="OBT_COARSE_TYPE" signed="false">
        <xtce:UnitSet><xtce:Unit>s</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="32" encoding="unsigned"/>
      </xtce:IntegerParameterType>
      <xtce:FloatParameterType name="OBT_FINE_TYPE">
        <xtce:UnitSet><xtce:Unit>s</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="24" encoding="unsigned">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="1" coefficient="5.9604644775390625E-8"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <xtce:EnumeratedParameterType name="SUN_STATUS_TYPE">
        <xtce:IntegerDataEncoding sizeInBits="1" encoding="unsigned"/>
        <xtce:EnumerationList>
          <xtce:Enumeration value="0" label="NO_SUN"/>
          <xtce:Enumeration value="1" label="SUN_PRESENT"/>
        </xtce:EnumerationList>
      </xtce:EnumeratedParameterType>
      <xtce:EnumeratedParameterType name="MAG_STATUS_TYPE">
        <xtce:IntegerDataEncoding sizeInBits="1" encoding="unsigned"/>
        <xtce:EnumerationList>
          <xtce:Enumeration value="0" label="MAG_OFF"/>
          <xtce:Enumeration value="1" label="MAG_VALID"/>
        </xtce:EnumerationList>
      </xtce:EnumeratedParameterType>
      <xtce:EnumeratedParameterType name="COIL_STATUS_TYPE">
        <xtce:IntegerDataEncoding sizeInBits="1" encoding="unsigned"/>
        <xtce:EnumerationList>
          <xtce:Enumeration value="0" label="NO_COMMAND"/>
          <xtce:Enumeration value="1" label="NEW_COMMAND"/>
        </xtce:EnumerationList>
      </xtce:EnumeratedParameterType>
      <!-- Sun angles: 16-bit two's complement counts of 90/2^15 deg (+-90 deg). -->
      <xtce:FloatParameterType name="SUN_ANGLE_TYPE">
        <xtce:UnitSet><xtce:Unit>deg</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="twosComplement">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="1" coefficient="0.00274658203125"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <!-- Magnetometer: unsigned 16-bit counts, each axis with its pre-flight offset and scale
           (about 2 nT a count, +-65 000 nT). -->
      <xtce:FloatParameterType name="MAG_X_TYPE">
        <xtce:UnitSet><xtce:Unit>nT</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="unsigned">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="0" coefficient="-65521.4"/>
              <xtce:Term exponent="1" coefficient="1.99957"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <xtce:FloatParameterType name="MAG_Y_TYPE">
        <xtce:UnitSet><xtce:Unit>nT</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="unsigned">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="0" coefficient="-65544.9"/>
              <xtce:Term exponent="1" coefficient="2.00031"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <xtce:FloatParameterType name="MAG_Z_TYPE">
        <xtce:UnitSet><xtce:Unit>nT</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="unsigned">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="0" coefficient="-65502.7"/>
              <xtce:Term exponent="1" coefficient="1.99912"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <xtce:EnumeratedParameterType name="HCI_EDGE_TYPE">
        <xtce:IntegerDataEncoding sizeInBits="2" encoding="unsigned"/>
        <xtce:EnumerationList>
          <xtce:Enumeration value="0" label="NO_EDGE"/>
          <xtce:Enumeration value="1" label="EARTH_IN"/>
          <xtce:Enumeration value="2" label="EARTH_OUT"/>
        </xtce:EnumerationList>
      </xtce:EnumeratedParameterType>
      <!-- Coil dipole command: 16-bit two's complement counts of 2^-10 A m^2 (+-32 A m^2). -->
      <xtce:FloatParameterType name="COIL_DIPOLE_TYPE">
        <xtce:UnitSet><xtce:Unit>A m^2</xtce:Unit></xtce:UnitSet>
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="twosComplement">
          <xtce:DefaultCalibrator>
            <xtce:PolynomialCalibrator>
              <xtce:Term exponent="1" coefficient="0.0009765625"/>
            </xtce:PolynomialCalibrator>
          </xtce:DefaultCalibrator>
        </xtce:IntegerDataEncoding>
      </xtce:FloatParameterType>
      <!-- CCSDS packet error control: CRC-16-CCITT (polynomial 0x1021, initial value 0xFFFF)
           over every octet of the packet before it. -->
      <xtce:IntegerParameterType name="CRC16_TYPE" signed="false">
        <xtce:IntegerDataEncoding sizeInBits="16" encoding="unsigned">
          <xtce:ErrorDetectCorrect>
            <xtce:CRC width="16">
              <xtce:Polynomial>1021</xtce:Polynomial>
              <xtce:InitRemainder>FFFF</xtce:InitRemainder>
              <xtce:FinalXOR>0000</xtce:FinalXOR>
            </xtce:CRC>
          </xtce:ErrorDetectCorrect>
        </xtce:IntegerDataEncoding>
      </xtce:IntegerParameterType>
    </xtce:ParameterTypeSet>
    <xtce:ParameterSet>
      <xtce:Parameter name="VERSION" parameterTypeRef="UINT3"/>
      <xtce:Parameter name="TYPE" parameterTypeRef="UINT1"/>
      <xtce:Parameter name="SEC_HDR_FLG" parameterTypeRef="UINT1"/>
      <xtce:Parameter name="PKT_APID" parameterTypeRef="UINT11"/>
      <xtce:Parameter name="SEQ_FLGS" parameterTypeRef="UINT2"/>
      <xtce:Parameter name="SRC_SEQ_CTR" parameterTypeRef="UINT14"/>
      <xtce:Parameter name="PKT_LEN" parameterTypeRef="UINT16"/>
      <xtce:Parameter name="OBT_COARSE" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="OBT_FINE" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="FSS_STATUS" parameterTypeRef="SUN_STATUS_TYPE"/>
      <xtce:Parameter name="MAG_STATUS" parameterTypeRef="MAG_STATUS_TYPE"/>
      <xtce:Parameter name="COIL_STATUS" parameterTypeRef="COIL_STATUS_TYPE"/>
      <xtce:Parameter name="SPARE5" parameterTypeRef="UINT5"/>
      <xtce:Parameter name="FSS_ALPHA" parameterTypeRef="SUN_ANGLE_TYPE"/>
      <xtce:Parameter name="FSS_BETA" parameterTypeRef="SUN_ANGLE_TYPE"/>
      <xtce:Parameter name="MAG_X" parameterTypeRef="MAG_X_TYPE"/>
      <xtce:Parameter name="MAG_Y" parameterTypeRef="MAG_Y_TYPE"/>
      <xtce:Parameter name="MAG_Z" parameterTypeRef="MAG_Z_TYPE"/>
      <xtce:Parameter name="HCI_EDGE_1" parameterTypeRef="HCI_EDGE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_COARSE_1" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_FINE_1" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="HCI_EDGE_2" parameterTypeRef="HCI_EDGE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_COARSE_2" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_FINE_2" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="HCI_EDGE_3" parameterTypeRef="HCI_EDGE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_COARSE_3" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_FINE_3" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="HCI_EDGE_4" parameterTypeRef="HCI_EDGE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_COARSE_4" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="HCI_OBT_FINE_4" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="COIL_OBT_COARSE" parameterTypeRef="OBT_COARSE_TYPE"/>
      <xtce:Parameter name="COIL_OBT_FINE" parameterTypeRef="OBT_FINE_TYPE"/>
      <xtce:Parameter name="COIL_X" parameterTypeRef="COIL_DIPOLE_TYPE"/>
      <xtce:Parameter name="COIL_Y" parameterTypeRef="COIL_DIPOLE_TYPE"/>
      <xtce:Parameter name="COIL_Z" parameterTypeRef="COIL_DIPOLE_TYPE"/>
      <xtce:Parameter name="PKT_CRC" parameterTypeRef="CRC16_TYPE"/>
    </xtce:ParameterSet>
    <xtce:ContainerSet>
      <xtce:SequenceContainer name="CCSDSPacket" abstract="true">
        <xtce:EntryList>
          <xtce:ParameterRefEntry parameterRef="VERSION"/>
          <xtce:ParameterRefEntry parameterRef="TYPE"/>
          <xtce:ParameterRefEntry parameterRef="SEC_HDR_FLG"/>
          <xtce:ParameterRefEntry parameterRef="PKT_APID"/>
          <xtce:ParameterRefEntry parameterRef="SEQ_FLGS"/>
          <xtce:ParameterRefEntry parameterRef="SRC_SEQ_CTR"/>
          <xtce:ParameterRefEntry parameterRef="PKT_LEN"/>
        </xtce:EntryList>
      </xtce:SequenceContainer>
      <xtce:SequenceContainer name="AttitudeFrame">
        <xtce:EntryList>
          <xtce:ParameterRefEntry parameterRef="OBT_COARSE"/>
          <xtce:ParameterRefEntry parameterRef="OBT_FINE"/>
          <xtce:ParameterRefEntry parameterRef="FSS_STATUS"/>
          <xtce:ParameterRefEntry parameterRef="MAG_STATUS"/>
          <xtce:ParameterRefEntry parameterRef="COIL_STATUS"/>
          <xtce:ParameterRefEntry parameterRef="SPARE5"/>
          <xtce:ParameterRefEntry parameterRef="FSS_ALPHA"/>
          <xtce:ParameterRefEntry parameterRef="FSS_BETA"/>
          <xtce:ParameterRefEntry parameterRef="MAG_X"/>
          <xtce:ParameterRefEntry parameterRef="MAG_Y"/>
          <xtce:ParameterRefEntry parameterRef="MAG_Z"/>
          <xtce:ParameterRefEntry parameterRef="HCI_EDGE_1"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_COARSE_1"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_FINE_1"/>
          <xtce:ParameterRefEntry parameterRef="HCI_EDGE_2"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_COARSE_2"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_FINE_2"/>
          <xtce:ParameterRefEntry parameterRef="HCI_EDGE_3"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_COARSE_3"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_FINE_3"/>
          <xtce:ParameterRefEntry parameterRef="HCI_EDGE_4"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_COARSE_4"/>
          <xtce:ParameterRefEntry parameterRef="HCI_OBT_FINE_4"/>
          <xtce:ParameterRefEntry parameterRef="COIL_OBT_COARSE"/>
          <xtce:ParameterRefEntry parameterRef="COIL_OBT_FINE"/>
          <xtce:ParameterRefEntry parameterRef="COIL_X"/>
          <xtce:ParameterRefEntry parameterRef="COIL_Y"/>
          <xtce:ParameterRefEntry parameterRef="COIL_Z"/>
          <xtce:ParameterRefEntry parameterRef="PKT_CRC"/>
        </xtce:EntryList>
        <xtce:BaseContainer containerRef="CCSDSPacket">
          <xtce:RestrictionCriteria>
            <xtce:Comparison parameterRef="PKT_APID" value="321" useCalibratedValue="false"/>
          </xtce:RestrictionCriteria>
        </xtce:BaseContainer>
      </xtce:SequenceContainer>
    </xtce:ContainerSet>
  </xtce:TelemetryMetaData>
</xtce:SpaceSystem>

<?xml version='1.0' encoding='UTF-8'?>
<?xml-model href="https://pds.nasa.gov/pds4/pds/v1/PDS4_PDS_1I00.sch" schematypens="http://purl.oclc.org/dsdl/schematron" ?>
<Product_Observational xmlns="http://pds.nasa.gov/pds4/pds/v1" xmlns:pds="http://pds.nasa.gov/pds4/pds/v1" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://pds.nasa.gov/pds4/pds/v1     https://pds.nasa.gov/pds4/pds/v1/PDS4_PDS_1I00.xsd">
  <Identification_Area>
    <logical_identifier>urn:nasa:pds:msl_rems:data_calibrated:rme_458343672adr06860000000_______p1</logical_identifier>
    <version_id>1.0</version_id>
    <title>MARS SCIENCE LABORATORY ROVER ENVIRONMENTAL MONITORING STATION</title>
    <information_model_version>1.18.0.0</information_model_version>
    <product_class>Product_Observational</product_class>
    <Modification_History>
      <Modification_Detail>
        <modification_date>2026-07-17</modification_date>
        <version_id>1.0</version_id>
        <description>This label was modified to convert to PDS4.</description>
      </Modification_Detail>
    </Modification_History>
  </Identification_Area>
  <Observation_Area>
    <Time_Coordinates>
      <start_date_time>2026-02-08T14:49:47.371Z</start_date_time>
      <stop_date_time>2026-02-09T13:30:33.153Z</stop_date_time>
    </Time_Coordinates>
    <Primary_Result_Summary>
      <purpose>Science</purpose>
      <processing_level>Calibrated</processing_level>
      <Science_Facets>
        <domain>Atmosphere</domain>
        <discipline_name>Atmospheres</discipline_name>
        <facet1>Structure</facet1>
      </Science_Facets>
    </Primary_Result_Summary>
    <Investigation_Area>
      <name>MARS SCIENCE LABORATORY</name>
      <type>Mission</type>
      <Internal_Reference>
        <lid_reference>urn:nasa:pds:context:investigation:mission.mars_science_laboratory</lid_reference>
        <reference_type>data_to_investigation</reference_type>
      </Internal_Reference>
    </Investigation_Area>
    <Observing_System>
      <name>MSL</name>
      <Observing_System_Component>
        <name>ROVER ENVIRONMENTAL MONITORING STATION</name>
        <type>Instrument</type>
        <Internal_Reference>
          <lid_reference>urn:nasa:pds:context:instrument:rems.msl</lid_reference>
          <reference_type>is_instrument</reference_type>
        </Internal_Reference>
      </Observing_System_Component>
      <Observing_System_Component>
        <name>MARS SCIENCE LABORATORY</name>
        <type>Host</type>
        <Internal_Reference>
          <lid_reference>urn:nasa:pds:context:instrument_host:spacecraft.msl</lid_reference>
          <reference_type>is_instrument_host</reference_type>
        </Internal_Reference>
      </Observing_System_Component>
    </Observing_System>
    <Target_Identification>
      <name>MARS</name>
      <type>Planet</type>
      <Internal_Reference>
        <lid_reference>urn:nasa:pds:context:target:planet.mars</lid_reference>
        <reference_type>data_to_target</reference_type>
      </Internal_Reference>
    </Target_Identification>
  </Observation_Area>
  <Reference_List>
    <Internal_Reference>
      <lid_reference>urn:nasa:pds:msl_rems:document:rems_rdr_sis</lid_reference>
      <reference_type>data_to_document</reference_type>
      <comment>Data set catalog file</comment>
    </Internal_Reference>
    <Internal_Reference>
      <lid_reference>urn:nasa:pds:msl_rems:document:rems_rdr_volsis</lid_reference>
      <reference_type>data_to_document</reference_type>
      <comment>Data set catalog file</comment>
    </Internal_Reference>
    <Internal_Reference>
      <lid_reference>urn:nasa:pds:msl_rems:document:rems_adr_ds</lid_reference>
      <reference_type>data_to_document</reference_type>
      <comment>Data set catalog file</comment>
    </Internal_Reference>
  </Reference_List>
  <File_Area_Observational>
    <File>
      <file_name>RME_458343672ADR06860000000_______P1.TAB</file_name>
      <local_identifier>RME_458343672ADR06860000000_______P1_file</local_identifier>
      <creation_date_time>2026-06-25T01:24:33.995Z</creation_date_time>
      <records>1729</records>
    </File>
    <Table_Character>
      <offset unit="byte">0</offset>
      <records>1</records>
      <record_delimiter>Carriage-Return Line-Feed</record_delimiter>
      <Record_Character>
        <fields>4</fields>
        <groups>0</groups>
        <record_length unit="byte">152</record_length>
        <Field_Character>
          <name>TIMESTAMP</name>
          <field_number>1</field_number>
          <field_location unit="byte">1</field_location>
          <data_type>ASCII_Integer</data_type>
          <field_length unit="byte">10</field_length>
          <unit>SECOND</unit>
          <description>Number of seconds since noon 1-Jan-2000</description>
          </Field_Character>
        <Field_Character>
          <name>LMST</name>
          <field_number>2</field_number>
          <field_location unit="byte">13</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">18</field_length>
          <description>Local Mean Solar Time. It is in the format SSSSSMHH:MM:SS.sss where: SS - Sol number (00000-99999) M - sol/time separator HH - hour (0-23) MM - minute (0-59) SS - second (0-59) sss - fractions of second (000-999)</description>
          </Field_Character>
        <Field_Character>
          <name>LTST</name>
          <field_number>3</field_number>
          <field_location unit="byte">34</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">14</field_length>
          <description>Local True Solar Time with respect to the rover position. It is in the format SSSSS HH:MM:SS.sss where: SS - Sol number (00000-99999) HH - hour (0-23) MM - minute (0-59) SS - second (0-59)</description>
          </Field_Character>
        <Field_Character>
          <name>UV_DUST_ATTENUATION</name>
          <field_number>4</field_number>
          <field_location unit="byte">50</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <description>Magnitude of the attenuation produced by dust deposited over the UV sensor (1 = no attenuation; 0 = total attenuation)</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
      </Record_Character>
    </Table_Character>
    <Table_Character>
      <offset unit="byte">152</offset>
      <records>1728</records>
      <record_delimiter>Carriage-Return Line-Feed</record_delimiter>
      <Record_Character>
        <fields>16</fields>
        <groups>0</groups>
        <record_length unit="byte">152</record_length>
        <Field_Character>
          <name>TIMESTAMP</name>
          <field_number>1</field_number>
          <field_location unit="byte">1</field_location>
          <data_type>ASCII_Integer</data_type>
          <field_length unit="byte">10</field_length>
          <unit>SECOND</unit>
          <description>Number of seconds since noon 1-Jan-2000</description>
          </Field_Character>
        <Field_Character>
          <name>LMST</name>
          <field_number>2</field_number>
          <field_location unit="byte">13</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">18</field_length>
          <description>Local Mean Solar Time. It is in the format SSSSSMHH:MM:SS.sss where: SS - Sol number (00000-99999) M - sol/time separator HH - hour (0-23) MM - minute (0-59) SS - second (0-59) sss - fractions of second (000-999)</description>
          </Field_Character>
        <Field_Character>
          <name>LTST</name>
          <field_number>3</field_number>
          <field_location unit="byte">34</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">14</field_length>
          <description>Local True Solar Time with respect to the rover position. It is in the format SSSSS HH:MM:SS.sss where: SS - Sol number (00000-99999) HH - hour (0-23) MM - minute (0-59) SS - second (0-59)</description>
          </Field_Character>
        <Field_Character>
          <name>SOLAR_LONGITUDE_ANGLE</name>
          <field_number>4</field_number>
          <field_location unit="byte">50</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Solar azimuth angle relative to REMS rover frame (+X points to the front of the rover; +Z points up; +Y completes the right handed frame; the origin is on the rover deck, between the rover middle wheels) It is the angle between the positive X-axis and the orthogonal projection of the Sun onto the XY plane. It increases in the counterclockwise sense about the positive Z-axis. Range of -180 to 180 degrees.</description>
          </Field_Character>
        <Field_Character>
          <name>SOLAR_ZENITHAL_ANGLE</name>
          <field_number>5</field_number>
          <field_location unit="byte">58</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Solar elevation angle relative to REMS rover frame (+X points to the front of the rover; +Z points up; +Y completes the right handed frame; the origin is on the rover deck, between the rover middle wheels) It is the angle between the direction of the Sun and the positive Z-axis. A value of 0 degrees represents Sun at frame's zenith, while a value of 180 degrees represents Sun at frame's nadir. Range of 0 to 180 degrees.</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_POSITION_X</name>
          <field_number>6</field_number>
          <field_location unit="byte">66</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">9</field_length>
          <unit>METER</unit>
          <description>Rover position relative to landing site. It is the x-component of the rover's position relative to landing site, expressed with respect to MSL_TOPO frame (+X is along the local north direction; +Z is along the outward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located at the landing site)</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_POSITION_Y</name>
          <field_number>7</field_number>
          <field_location unit="byte">76</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">9</field_length>
          <unit>METER</unit>
          <description>Rover position relative to landing site. It is the y-component of the rover's position relative to landing site, expressed with respect to MSL_TOPO frame (+X is along the local north direction; +Z is along the outward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located at the landing site)</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_POSITION_Z</name>
          <field_number>8</field_number>
          <field_location unit="byte">86</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">9</field_length>
          <unit>METER</unit>
          <description>Rover position relative to landing site. It is the z-component of the rover's position relative to landing site, expressed with respect to MSL_TOPO frame (+X is along the local north direction; +Z is along the outward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located at the landing site)</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_VELOCITY</name>
          <field_number>9</field_number>
          <field_location unit="byte">96</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>METERS/HOUR</unit>
          <description>Rover velocity</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_PITCH</name>
          <field_number>10</field_number>
          <field_location unit="byte">104</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Rover pitch, or counterclockwise rotation angle about the +Y-axis of the MSL_LOCAL_LEVEL frame. MSL_LOCAL_LEVEL frame is defined as follows: +X is along the local north direction; +Z is along the downward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located between the rover's middle wheels and moves with the rover.</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_YAW</name>
          <field_number>11</field_number>
          <field_location unit="byte">112</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Rover yaw, or counterclockwise rotation angle about the +Z-axis of the MSL_LOCAL_LEVEL frame. MSL_LOCAL_LEVEL frame is defined as follows: +X is along the local north direction; +Z is along the downward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located between the rover's middle wheels and moves with the rover.</description>
          </Field_Character>
        <Field_Character>
          <name>ROVER_ROLL</name>
          <field_number>12</field_number>
          <field_location unit="byte">120</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Rover roll, or counterclockwise rotation angle about the +X-axis of the MSL_LOCAL_LEVEL frame. MSL_LOCAL_LEVEL frame is defined as follows: +X is along the local north direction; +Z is along the downward normal at the landing site; +Y completes the right hand frame; the origin of this frame is located between the rover's middle wheels and moves with the rover.</description>
          </Field_Character>
        <Field_Character>
          <name>MASTHEAD_AZIMUTH</name>
          <field_number>13</field_number>
          <field_location unit="byte">128</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Masthead azimuth angle. Range of -180 to 180 degrees. An azimuth angle of 1 degree represents rover looking backward, an azimuth angle of 91 degrees represents rover looking to the left, an azimuth angle of -179 degrees represents rover looking forward, and an azimuth angle of -89 degrees represents rover looking to the right.</description>
          </Field_Character>
        <Field_Character>
          <name>MASTHEAD_ELEVATION</name>
          <field_number>14</field_number>
          <field_location unit="byte">136</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>Masthead elevation angle. Range of 0 to 360 degrees. An elevation angle of 1 degree represents rover looking down, an elevation angle of 91 degrees represents rover looking forward and an elevation angle of 181 degrees represents rover looking at the zenith.</description>
          </Field_Character>
        <Field_Character>
          <name>ARM_STILL</name>
          <field_number>15</field_number>
          <field_location unit="byte">145</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">1</field_length>
          <description>Flag to indicate whether the arm is still; 1 = still; 0 = in motion.</description>
          </Field_Character>
        <Field_Character>
          <name>ARM_STOWED</name>
          <field_number>16</field_number>
          <field_location unit="byte">149</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">1</field_length>
          <description>Flag to indicate whether the arm is stowed; 1 = stowed; 0 = unstowed.</description>
          </Field_Character>
      </Record_Character>
    </Table_Character>
  </File_Area_Observational>
  <File_Area_Observational_Supplemental>
    <File>
      <file_name>RME_458343672ADR06860000000_______P1.LBL</file_name>
      <local_identifier>RME_458343672ADR06860000000_______P1_pds3file</local_identifier>
    </File>
    <Stream_Text>
      <local_identifier>RME_458343672ADR06860000000_______P1_pds3file_stream</local_identifier>
      <offset unit="byte">0</offset>
      <parsing_standard_id>PDS3</parsing_standard_id>
      <record_delimiter>Carriage-Return Line-Feed</record_delimiter>
    </Stream_Text>
  </File_Area_Observational_Supplemental>
</Product_Observational>

<?xml version='1.0' encoding='UTF-8'?>
<?xml-model href="https://pds.nasa.gov/pds4/pds/v1/PDS4_PDS_1I00.sch" schematypens="http://purl.oclc.org/dsdl/schematron" ?>
<Product_Observational xmlns="http://pds.nasa.gov/pds4/pds/v1" xmlns:pds="http://pds.nasa.gov/pds4/pds/v1" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://pds.nasa.gov/pds4/pds/v1     https://pds.nasa.gov/pds4/pds/v1/PDS4_PDS_1I00.xsd">
  <Identification_Area>
    <logical_identifier>urn:nasa:pds:msl_rems:data_calibrated:rme_454615519rmd06440000000_______p1</logical_identifier>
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
      <lid_reference>urn:nasa:pds:msl_rems:document:rems_modrdr_ds</lid_reference>
      <reference_type>data_to_document</reference_type>
      <comment>Data set catalog file</comment>
    </Internal_Reference>
  </Reference_List>
  <File_Area_Observational>
    <File>
      <file_name>RME_454615519RMD06440000000_______P1.TAB</file_name>
      <local_identifier>RME_454615519RMD06440000000_______P1_file</local_identifier>
      <creation_date_time>2026-06-25T01:24:29.932Z</creation_date_time>
      <records>1728</records>
    </File>
    <Table_Character>
      <local_identifier>RME_454615519RMD06440000000_______P1_table_character</local_identifier>
      <offset unit="byte">0</offset>
      <records>1728</records>
      <record_delimiter>Carriage-Return Line-Feed</record_delimiter>
      <Record_Character>
        <fields>40</fields>
        <groups>0</groups>
        <record_length unit="byte">372</record_length>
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
          <name>HORIZONTAL_WIND_SPEED</name>
          <field_number>4</field_number>
          <field_location unit="byte">50</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>METERS/SECOND</unit>
          <description>The horizontal wind direction refers to the local incoming direction of wind and it is defined clockwise w.r.t. North</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>VERTICAL_WIND_SPEED</name>
          <field_number>5</field_number>
          <field_location unit="byte">58</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>METERS/SECOND</unit>
          <description>The vertical wind speed, is the wind speed along the vector defined by the local gravity</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>WIND_DIRECTION</name>
          <field_number>6</field_number>
          <field_location unit="byte">66</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>DEGREE</unit>
          <description>The wind direction refers to the local incoming direction of wind and it is defined clockwise w.r.t. North</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>WS_CONFIDENCE_LEVEL</name>
          <field_number>7</field_number>
          <field_location unit="byte">75</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the confidence level for the wind sensor; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: ASIC temperature; 0 = less than -50C; 1 = more than -50C; - Byte 1: ASIC noise; 0 = electronic noise (warning); 1 = no electronic noise; - Byte 2: Rover movement; 0 = moving; 1 = still; - Byte 3: Wind Sensor correctly configured based on air temperature; 0 = wrong configuration; 1 = good configuration; - Byte 4: Wind direction; 0 = rear wind; 1 = front wind; - Byte 5: Wind observation reliability; 0 = preliminary; 1 = reliable;</description>
          <Special_Constants>
            <unknown_constant>XXXXXX</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>BRIGHTNESS_TEMP</name>
          <field_number>8</field_number>
          <field_location unit="byte">85</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Brightness temperature</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>BRIGHTNESS_TEMP_LONG_TERM_UNCERTAINTY</name>
          <field_number>9</field_number>
          <field_location unit="byte">93</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Absolute systematic uncertainty of the brightness temperature</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>BRIGHTNESS_TEMP_SHORT_TERM_UNCERTAINTY</name>
          <field_number>10</field_number>
          <field_location unit="byte">101</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Relative systematic uncertainty of the brightness temperature</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>GTS_CONFIDENCE_LEVEL</name>
          <field_number>11</field_number>
          <field_location unit="byte">110</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the GTS confidence level; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: ASIC power supply range; 0 = out of range; 1 = in range (V = [4.87 - 4.97]); - Byte 1: GTS recalibration quality; 0 = low quality; 1 = high quality; - Byte 2: Rover movement; 0 = moving; 1 = still; - Byte 3: Shadow in GTS Field of View 0 = full or partial shadow; 1 = no shadow;</description>
          <Special_Constants>
            <unknown_constant>XXXX</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>BOOM1_LOCAL_AIR_TEMP</name>
          <field_number>12</field_number>
          <field_location unit="byte">120</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Local temperature for boom 1</description>
          </Field_Character>
        <Field_Character>
          <name>ATS_BOOM1_CONFIDENCE_LEVEL</name>
          <field_number>13</field_number>
          <field_location unit="byte">129</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the boom 1 ATS confidence level; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: ASIC temperature; 0 = less than -50C; 1 = more than -50C; - Byte 1: Wind Sensor status; 0 = WS off; 1 = WS on; - Byte 2: ASIC power supply range; 0 = out of range; 1 = in range (valid ranges: [4.71 - 4.79], [4.82 - 4.98], [5.11 - 5.19]); - Byte 3: Wind speed; 0 = wind speed &gt; TBD; 1 = wind speed &lt; TBD; - Byte 4: Wind direction with respect to each boom; 0 = from RTG or rover desk; 1 = free to rover perturbation; - Byte 5: Shadow; 0 = no shadow or partial shadow in tip or intermediate sensors; 1 = total shadow in both sensors or at night; - Byte 6: Boom in shadow; 0 = no shadow or partial shadow; 1 = total shadow or at night; - Byte 7: Observation reliability; 0 = unreliable; 1 = reliable;</description>
          </Field_Character>
        <Field_Character>
          <name>BOOM2_LOCAL_AIR_TEMP</name>
          <field_number>14</field_number>
          <field_location unit="byte">139</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Local temperature for boom 2</description>
          </Field_Character>
        <Field_Character>
          <name>ATS_BOOM2_CONFIDENCE_LEVEL</name>
          <field_number>15</field_number>
          <field_location unit="byte">148</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the boom 2 ATS confidence level; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: ASIC temperature; 0 = less than -50C; 1 = more than -50C; - Byte 1: Wind Sensor status; 0 = WS off; 1 = WS on; - Byte 2: ASIC power supply range; 0 = out of range; 1 = in range (valid ranges: [4.71 - 4.79], [4.82 - 4.98], [5.11 - 5.19]); - Byte 3: Wind speed; 0 = wind speed &gt; TBD; 1 = wind speed &lt; TBD; - Byte 4: Wind direction with respect to each boom; 0 = from RTG or rover desk; 1 = free to rover perturbation; - Byte 5: Shadow; 0 = no shadow or partial shadow in tip or intermediate sensors; 1 = total shadow in both sensors or at night; - Byte 6: Boom in shadow; 0 = no shadow or partial shadow; 1 = total shadow or at night; - Byte 7: Observation reliability; 0 = unreliable; 1 = reliable;</description>
          </Field_Character>
        <Field_Character>
          <name>AMBIENT_TEMP</name>
          <field_number>16</field_number>
          <field_location unit="byte">158</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Estimated ambient air temperature</description>
          </Field_Character>
        <Field_Character>
          <name>AMBIENT_TEMP_CONFIDENCE_LEVEL</name>
          <field_number>17</field_number>
          <field_location unit="byte">167</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">12</field_length>
          <description>String representing the ambient temperature confidence level; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: ASIC temperature; 0 = less than -50C; 1 = more than -50C; - Byte 1: Wind Sensor status; 0 = WS off; 1 = WS on; - Byte 2: ASIC power supply range; 0 = out of range; 1 = in range (valid ranges: [4.71 - 4.79], [4.82 - 4.98], [5.11 - 5.19]); - Byte 3: Wind speed; 0 = wind speed &gt; TBD; 1 = wind speed &lt; TBD; - Byte 4: Wind direction with respect to each boom; 0 = from RTG or rover desk; 1 = free to rover perturbation; - Byte 5: Shadow; 0 = no shadow or partial shadow; 1 = total shadow or at night; - Byte 6: Boom in shadow; 0 = no shadow or partial shadow; 1 = total shadow or at night; - Byte 7: Operational range (error &lt; 5 kelvin); 0 = error higher than operational range; 1 = error in operational range; - Byte 8: Observation reliability; 0 = unreliable; 1 = reliable;</description>
          </Field_Character>
        <Field_Character>
          <name>UV_A</name>
          <field_number>18</field_number>
          <field_location unit="byte">181</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band A</description>
          </Field_Character>
        <Field_Character>
          <name>UV_B</name>
          <field_number>19</field_number>
          <field_location unit="byte">189</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band B</description>
          </Field_Character>
        <Field_Character>
          <name>UV_C</name>
          <field_number>20</field_number>
          <field_location unit="byte">197</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band C</description>
          </Field_Character>
        <Field_Character>
          <name>UV_ABC</name>
          <field_number>21</field_number>
          <field_location unit="byte">205</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band ABC</description>
          </Field_Character>
        <Field_Character>
          <name>UV_D</name>
          <field_number>22</field_number>
          <field_location unit="byte">213</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band D</description>
          </Field_Character>
        <Field_Character>
          <name>UV_E</name>
          <field_number>23</field_number>
          <field_location unit="byte">221</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>W/m**2</unit>
          <description>Ultraviolet radiation in band E</description>
          </Field_Character>
        <Field_Character>
          <name>UV_A_UNCERTAINTY</name>
          <field_number>24</field_number>
          <field_location unit="byte">229</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band A</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UV_B_UNCERTAINTY</name>
          <field_number>25</field_number>
          <field_location unit="byte">237</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band B</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UV_C_UNCERTAINTY</name>
          <field_number>26</field_number>
          <field_location unit="byte">245</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band C</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UV_ABC_UNCERTAINTY</name>
          <field_number>27</field_number>
          <field_location unit="byte">253</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band ABC</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UV_D_UNCERTAINTY</name>
          <field_number>28</field_number>
          <field_location unit="byte">261</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band D</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UV_E_UNCERTAINTY</name>
          <field_number>29</field_number>
          <field_location unit="byte">269</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Systematic uncertainty in the ultraviolet radiation band E</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>UVS_CONFIDENCE_LEVEL</name>
          <field_number>30</field_number>
          <field_location unit="byte">278</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the confidence level for the ultraviolet sensor; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: Global irradiance; 0 = no global irradiance; 1 = global irradiance (SZA in (0,30)); - Byte 1: Diffuse irradiance; 0 = no diffuse irradiance; 1 = diffuse irradiance (SZA in (30,inf)); - Byte 2: Arm position; 0 = unstowed; 1 = stowed; - Byte 3: Shadow; 0 = partial or total shadow; 1 = no shadow; - Byte 4: Dust sensor degradation; 0 = attenuation by dust unknown or attenuation above 10%; 1 = attenuation by dust below 10%</description>
          </Field_Character>
        <Field_Character>
          <name>LOCAL_RELATIVE_HUMIDITY</name>
          <field_number>31</field_number>
          <field_location unit="byte">288</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <description>Local relative humidity at humidity sensor</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>HS_TEMP</name>
          <field_number>32</field_number>
          <field_location unit="byte">296</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>KELVIN</unit>
          <description>Humidity sensor operating temperature at the time of data collection</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>LOCAL_RELATIVE_HUMIDITY_UNCERTAINTY</name>
          <field_number>33</field_number>
          <field_location unit="byte">304</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>%</unit>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>VOLUME_MIXING_RATIO</name>
          <field_number>34</field_number>
          <field_location unit="byte">312</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">8</field_length>
          <unit>ppm</unit>
          <description>Volume mixing ratio</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>VOLUME_MIXING_RATIO_UNCERTAINTY</name>
          <field_number>35</field_number>
          <field_location unit="byte">321</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>ppm</unit>
          <description>Uncertainty for the volume mixing ratio.</description>
          <Special_Constants>
            <unknown_constant>-999.00</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>HS_CONFIDENCE_LEVEL</name>
          <field_number>36</field_number>
          <field_location unit="byte">330</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the confidence level for the humidity; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: Humidity observation reliability; 0 = preliminary; 1 = reliable; - Byte 1: Relative humidity quality; 0 = bad; 1 = good; - Byte 2: Obtained H2O volume mixing ratio in range (ppm &lt; 400); 0 = out of range; 1 = in range;</description>
          <Special_Constants>
            <unknown_constant>XXXX</unknown_constant>
          </Special_Constants>
        </Field_Character>
        <Field_Character>
          <name>PS_CONFIGURATION</name>
          <field_number>37</field_number>
          <field_location unit="byte">341</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">2</field_length>
          <description>Pressure sensor configuration. First character: '1' = oscillator 1 on '2' = oscillator 2 on Second character: 'L' = low resolution 'H' = high resolution</description>
          </Field_Character>
        <Field_Character>
          <name>PRESSURE</name>
          <field_number>38</field_number>
          <field_location unit="byte">345</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>PASCAL</unit>
          <description>Pressure</description>
          </Field_Character>
        <Field_Character>
          <name>PRESSURE_UNCERTAINTY</name>
          <field_number>39</field_number>
          <field_location unit="byte">353</field_location>
          <data_type>ASCII_Real</data_type>
          <field_length unit="byte">7</field_length>
          <unit>PASCAL</unit>
          <description>Pressure absolute accuracy</description>
          </Field_Character>
        <Field_Character>
          <name>PS_CONFIDENCE_LEVEL</name>
          <field_number>40</field_number>
          <field_location unit="byte">362</field_location>
          <data_type>ASCII_String</data_type>
          <field_length unit="byte">8</field_length>
          <description>String representing the confidence level for the pressure sensor; 0 = bad; 1 = good; X = unknown; (byte 0 is on the left end) - Byte 0: Oscillator; 0 = oscillator 1; 1 = oscillator 2; - Byte 1: Shadow effect; 0 = shadow effect; 1 = no shadow effect;</description>
          </Field_Character>
      </Record_Character>
    </Table_Character>
  </File_Area_Observational>
  <File_Area_Observational_Supplemental>
    <File>
      <file_name>RME_454615519RMD06440000000_______P1.LBL</file_name>
      <local_identifier>RME_454615519RMD06440000000_______P1_pds3file</local_identifier>
    </File>
    <Stream_Text>
      <local_identifier>RME_454615519RMD06440000000_______P1_pds3file_stream</local_identifier>
      <offset unit="byte">0</offset>
      <parsing_standard_id>PDS3</parsing_standard_id>
      <record_delimiter>Carriage-Return Line-Feed</record_delimiter>
    </Stream_Text>
  </File_Area_Observational_Supplemental>
</Product_Observational>
